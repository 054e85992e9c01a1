# Where the services find the mesh: the "router" Service first (the nearest ready router:
# trafficDistribution PreferClose), then every router pod by name as a fall-back.
apiVersion: v1
kind: ConfigMap
metadata:
  name: skytether-bus
data:
  SKYTETHER_ZENOH_CONNECT: >-
    tcp/router:7447,tcp/router-0.router-mesh:7447,tcp/router-1.router-mesh:7447,tcp/router-2.router-mesh:7447
