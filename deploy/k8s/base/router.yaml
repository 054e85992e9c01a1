# Zenoh routers: one per node (preferred anti-affinity), each connected to all the others, so
# losing one never cuts the mesh apart. Clients reach them through the "router" Service.
apiVersion: v1
kind: Service
metadata:
  name: router-mesh
  labels: { app.kubernetes.io/name: router }
spec:
  clusterIP: None                # headless: router-N.router-mesh resolves to pod N
  publishNotReadyAddresses: true # the mesh forms before the routers report ready
  selector: { app.kubernetes.io/name: router }
  ports:
    - { name: zenoh, port: 7447, targetPort: zenoh }
---
apiVersion: v1
kind: Service
metadata:
  name: router
  labels: { app.kubernetes.io/name: router }
spec:
  selector: { app.kubernetes.io/name: router }
  trafficDistribution: PreferClose
  ports:
    - { name: zenoh, port: 7447, targetPort: zenoh }
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: router
  labels: { app.kubernetes.io/name: router }
spec:
  serviceName: router-mesh
  replicas: 3
  podManagementPolicy: Parallel
  selector:
    matchLabels: { app.kubernetes.io/name: router }
  template:
    metadata:
      labels: { app.kubernetes.io/name: router }
    spec:
      affinity:
        podAntiAffinity:
          preferredDuringSchedulingIgnoredDuringExecution:
            - weight: 100
              podAffinityTerm:
                topologyKey: kubernetes.io/hostname
                labelSelector:
                  matchLabels: { app.kubernetes.io/name: router }
      securityContext: { runAsNonRoot: true, runAsUser: 10001 }
      containers:
        - name: router
          image: skytether
          args: ["router", "--listen", "tcp/0.0.0.0:7447", "--config", "/etc/zenoh/router.json5",
                 "--connect",
                 "tcp/router-0.router-mesh:7447,tcp/router-1.router-mesh:7447,tcp/router-2.router-mesh:7447"]
          ports:
            - { name: zenoh, containerPort: 7447 }
          readinessProbe:
            exec:
              command: ["skytether", "health", "router", "--connect", "tcp/127.0.0.1:7447",
                        "--config", "/etc/skytether/client.json5"]
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec:
              command: ["skytether", "health", "router", "--connect", "tcp/127.0.0.1:7447",
                        "--config", "/etc/skytether/client.json5"]
            initialDelaySeconds: 10
            periodSeconds: 20
            timeoutSeconds: 8
            failureThreshold: 3
          resources:
            requests: { cpu: 50m, memory: 128Mi }
            limits: { memory: 192Mi }
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh-router, mountPath: /etc/zenoh, readOnly: true }
            - { name: probe, mountPath: /etc/skytether, readOnly: true }
      volumes:
        - name: zenoh-router
          secret: { secretName: zenoh-router }
        - name: probe
          secret:
            secretName: zenoh-clients
            items: [{ key: client.json5, path: client.json5 }]
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: router
spec:
  maxUnavailable: 1
  selector:
    matchLabels: { app.kubernetes.io/name: router }
