# The web console: no login of its own, so its Service is cluster-internal only (reach it with
# kubectl port-forward svc/console 8080 8765, or put an authenticating proxy in front).
apiVersion: v1
kind: Service
metadata:
  name: console
  labels: { app.kubernetes.io/name: console }
spec:
  type: ClusterIP
  selector: { app.kubernetes.io/name: console }
  ports:
    - { name: http, port: 8080, targetPort: http }
    - { name: foxglove, port: 8765, targetPort: foxglove }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: console
  labels: { app.kubernetes.io/name: console }
spec:
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: console }
  template:
    metadata:
      labels: { app.kubernetes.io/name: console }
    spec:
      securityContext: { runAsNonRoot: true, runAsUser: 10001 }
      containers:
        - name: console
          image: skytether
          args: ["serve", "console", "--config", "/etc/skytether/console.json5",
                 "--listen", "0.0.0.0:8080", "--foxglove", "0.0.0.0:8765"]
          envFrom:
            - configMapRef: { name: skytether-bus }
          ports:
            - { name: http, containerPort: 8080 }
            - { name: foxglove, containerPort: 8765 }
          readinessProbe:  # live on the bus
            exec:
              command: ["skytether", "health", "console", "--config",
                        "/etc/skytether/console.json5"]
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:   # the page answers
            httpGet: { path: /healthz, port: http }
            initialDelaySeconds: 10
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests: { cpu: 100m, memory: 224Mi }
            limits: { memory: 320Mi }
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh, mountPath: /etc/skytether, readOnly: true }
      volumes:
        - name: zenoh
          secret:
            secretName: zenoh-clients
            items: [{ key: console.json5, path: console.json5 }]
