# The recorder writes MCAP files to a PersistentVolumeClaim; one at a time (Recreate), and 20 s
# to write the summary and index on SIGTERM.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: recordings
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests: { storage: 20Gi }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: recorder
  labels: { app.kubernetes.io/name: recorder }
spec:
  replicas: 1
  strategy: { type: Recreate }
  selector:
    matchLabels: { app.kubernetes.io/name: recorder }
  template:
    metadata:
      labels: { app.kubernetes.io/name: recorder }
    spec:
      terminationGracePeriodSeconds: 30
      securityContext: { runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001 }
      containers:
        - name: recorder
          image: skytether
          args: ["serve", "recorder", "--config", "/etc/skytether/recorder.json5", "--out",
                 "/data"]
          envFrom:
            - configMapRef: { name: skytether-bus }
          readinessProbe:
            exec:
              command: ["skytether", "health", "recorder", "--config",
                        "/etc/skytether/recorder.json5"]
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec:
              command: ["skytether", "health", "recorder", "--config",
                        "/etc/skytether/recorder.json5"]
            initialDelaySeconds: 30
            periodSeconds: 20
            timeoutSeconds: 8
            failureThreshold: 6
          resources:
            requests: { cpu: 100m, memory: 128Mi }
            limits: { memory: 192Mi }
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh, mountPath: /etc/skytether, readOnly: true }
            - { name: recordings, mountPath: /data }
      volumes:
        - name: zenoh
          secret:
            secretName: zenoh-clients
            items: [{ key: recorder.json5, path: recorder.json5 }]
        - name: recordings
          persistentVolumeClaim: { claimName: recordings }
