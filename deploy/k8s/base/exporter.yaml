# The exporter uploads missions to a real autopilot over MAVLink: scale it to 1 where an
# autopilot (or a ground link) listens on the URL below.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: exporter
  labels: { app.kubernetes.io/name: exporter }
spec:
  replicas: 0
  selector:
    matchLabels: { app.kubernetes.io/name: exporter }
  template:
    metadata:
      labels: { app.kubernetes.io/name: exporter }
    spec:
      securityContext: { runAsNonRoot: true, runAsUser: 10001 }
      containers:
        - name: exporter
          image: skytether
          args: ["serve", "exporter", "--config", "/etc/skytether/exporter.json5",
                 "--autopilot", "udpin://0.0.0.0:14540"]
          envFrom:
            - configMapRef: { name: skytether-bus }
          ports:
            - { name: mavlink, containerPort: 14540, protocol: UDP }
          readinessProbe:
            exec:
              command: ["skytether", "health", "exporter", "--config",
                        "/etc/skytether/exporter.json5"]
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec:
              command: ["skytether", "health", "exporter", "--config",
                        "/etc/skytether/exporter.json5"]
            initialDelaySeconds: 30
            periodSeconds: 20
            timeoutSeconds: 8
            failureThreshold: 6
          resources:
            requests: { cpu: 50m, memory: 96Mi }
            limits: { memory: 160Mi }
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh, mountPath: /etc/skytether, readOnly: true }
      volumes:
        - name: zenoh
          secret:
            secretName: zenoh-clients
            items: [{ key: exporter.json5, path: exporter.json5 }]
