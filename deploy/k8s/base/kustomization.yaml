# Skytether on Kubernetes: a mesh of Zenoh routers (StatefulSet + headless Service), planners
# (Deployment + HorizontalPodAutoscaler), the vehicle fleet, the recorder (PersistentVolumeClaim),
# the exporter and the web console.   kubectl kustomize deploy/k8s/base
# The Zenoh configs under zenoh/ are copies of deploy/zenoh/ (checked identical by
# tests/test_deploy.py; `make k8s-configs` copies them): replace the example passwords in both.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs: { app.kubernetes.io/part-of: skytether }
resources:
  - bus.yaml
  - router.yaml
  - planner.yaml
  - vehicle.yaml
  - recorder.yaml
  - exporter.yaml
  - console.yaml
images:
  - name: skytether
    newName: skytether
    newTag: "0.1.0"
secretGenerator:
  # Each pod mounts only its own user's file (items in the pod spec).
  - name: zenoh-router
    files: [zenoh/router.json5, zenoh/users.txt]
  - name: zenoh-clients
    files:
      - zenoh/planner.json5
      - zenoh/vehicle.json5
      - zenoh/recorder.json5
      - zenoh/exporter.json5
      - zenoh/console.json5
      - zenoh/client.json5
