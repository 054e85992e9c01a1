# A single-node test cluster (kind, minikube, k3s): two routers (the mesh and its fail-over on
# one node), one to two planners, a small volume, the image built locally:
#   docker build -f deploy/Dockerfile -t skytether:dev . && kind load docker-image skytether:dev
#   kubectl apply -k deploy/k8s/overlays/single-node
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: skytether-test
resources:
  - namespace.yaml
  - ../../base
images:
  - name: skytether
    newName: skytether
    newTag: dev
patches:
  - target: { kind: StatefulSet, name: router }
    patch: |-
      - op: replace
        path: /spec/replicas
        value: 2
      - op: replace
        path: /spec/template/spec/containers/0/args/6
        value: tcp/router-0.router-mesh:7447,tcp/router-1.router-mesh:7447
  - target: { kind: ConfigMap, name: skytether-bus }
    patch: |-
      - op: replace
        path: /data/SKYTETHER_ZENOH_CONNECT
        value: tcp/router:7447,tcp/router-0.router-mesh:7447,tcp/router-1.router-mesh:7447
  - target: { kind: Deployment, name: planner }
    patch: |-
      - op: replace
        path: /spec/replicas
        value: 1
  - target: { kind: HorizontalPodAutoscaler, name: planner }
    patch: |-
      - op: replace
        path: /spec/minReplicas
        value: 1
      - op: replace
        path: /spec/maxReplicas
        value: 2
  - target: { kind: PersistentVolumeClaim, name: recordings }
    patch: |-
      - op: replace
        path: /spec/resources/requests/storage
        value: 2Gi
