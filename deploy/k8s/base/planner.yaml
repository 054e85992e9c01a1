# Planners: each places, flies and fails over missions with the others through the bus; the
# autoscaler adds planners under CPU load (a new planner copies the missions in flight before it
# goes live) and removes them slowly (a removed planner's missions are taken over within 1 s).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: planner
  labels: { app.kubernetes.io/name: planner }
spec:
  replicas: 2
  selector:
    matchLabels: { app.kubernetes.io/name: planner }
  template:
    metadata:
      labels: { app.kubernetes.io/name: planner }
    spec:
      terminationGracePeriodSeconds: 20
      securityContext: { runAsNonRoot: true, runAsUser: 10001 }
      containers:
        - name: planner
          image: skytether
          args: ["serve", "planner", "--config", "/etc/skytether/planner.json5", "--workers", "2"]
          envFrom:
            - configMapRef: { name: skytether-bus }
          readinessProbe:
            exec:
              command: ["skytether", "health", "planner", "--config",
                        "/etc/skytether/planner.json5"]
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:  # generous: a router restart must not restart the planners
            exec:
              command: ["skytether", "health", "planner", "--config",
                        "/etc/skytether/planner.json5"]
            initialDelaySeconds: 30
            periodSeconds: 20
            timeoutSeconds: 8
            failureThreshold: 6
          resources:
            requests: { cpu: "1", memory: 544Mi }
            limits: { memory: 800Mi }
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh, mountPath: /etc/skytether, readOnly: true }
      volumes:
        - name: zenoh
          secret:
            secretName: zenoh-clients
            items: [{ key: planner.json5, path: planner.json5 }]
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: planner
spec:
  scaleTargetRef: { apiVersion: apps/v1, kind: Deployment, name: planner }
  minReplicas: 2
  maxReplicas: 8
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: { type: Utilization, averageUtilization: 70 }
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
      policies: [{ type: Pods, value: 1, periodSeconds: 120 }]
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: planner
spec:
  maxUnavailable: 1
  selector:
    matchLabels: { app.kubernetes.io/name: planner }
