# The simulated vehicle fleet (one process flies every aircraft of the bus).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vehicle
  labels: { app.kubernetes.io/name: vehicle }
spec:
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: vehicle }
  template:
    metadata:
      labels: { app.kubernetes.io/name: vehicle }
    spec:
      securityContext: { runAsNonRoot: true, runAsUser: 10001 }
      containers:
        - name: vehicle
          image: skytether
          args: ["serve", "vehicle", "--config", "/etc/skytether/vehicle.json5"]
          envFrom:
            - configMapRef: { name: skytether-bus }
          readinessProbe:
            exec:
              command: ["skytether", "health", "vehicle", "--config",
                        "/etc/skytether/vehicle.json5"]
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec:
              command: ["skytether", "health", "vehicle", "--config",
                        "/etc/skytether/vehicle.json5"]
            initialDelaySeconds: 30
            periodSeconds: 20
            timeoutSeconds: 8
            failureThreshold: 6
          resources:
            requests: { cpu: 250m, memory: 224Mi }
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
            items: [{ key: vehicle.json5, path: vehicle.json5 }]
