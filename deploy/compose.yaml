# The Skytether stack around an Eclipse Zenoh router, on one host.
#   docker compose -f deploy/compose.yaml up --build --scale planner=2
# Services connect in client mode with their own user (deploy/zenoh/*.json5, mounted as secrets,
# not baked into the image); the router authenticates them (users.txt) and enforces the ACL of
# router.json5. Every service restarts when it dies (restart: unless-stopped); a restarted
# planner is a new planner on the bus (its successors have taken its missions over).
# Several hosts: deploy/k8s/ (a router mesh), or docs/deploy.md "A mesh without an orchestrator".
name: skytether
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    restart: unless-stopped
    secrets:
      - { source: zenoh_router, target: /etc/zenoh/router.json5 }
      - { source: zenoh_users, target: /etc/zenoh/users.txt }
    ports:
      - "7447:7447"
    healthcheck:
      test: ["CMD-SHELL", "bash -c '</dev/tcp/127.0.0.1/7447' || exit 1"]
      interval: 5s
      timeout: 2s
      retries: 12

  planner:
    build: { context: .., dockerfile: deploy/Dockerfile }
    image: skytether:latest
    command: ["serve", "planner", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/planner.json5"]
    restart: unless-stopped
    secrets:
      - { source: zenoh_planner, target: /etc/skytether/planner.json5 }
    depends_on: { router: { condition: service_healthy } }
    healthcheck:  # this container's planner is live on the bus
      test: ["CMD", "skytether", "health", "planner", "--connect", "tcp/router:7447",
             "--config", "/etc/skytether/planner.json5"]
      interval: 10s
      timeout: 5s
      retries: 6
    deploy:
      replicas: 1
      resources: { limits: { memory: 600M } }

  vehicle:
    image: skytether:latest
    command: ["serve", "vehicle", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/vehicle.json5"]
    restart: unless-stopped
    secrets:
      - { source: zenoh_vehicle, target: /etc/skytether/vehicle.json5 }
    depends_on: { router: { condition: service_healthy }, planner: { condition: service_started } }
    deploy:
      resources: { limits: { memory: 300M } }

  recorder:
    image: skytether:latest
    command: ["serve", "recorder", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/recorder.json5", "--out", "/data"]
    volumes:
      - recordings:/data
    restart: unless-stopped
    secrets:
      - { source: zenoh_recorder, target: /etc/skytether/recorder.json5 }
    depends_on: { router: { condition: service_healthy } }
    stop_grace_period: 20s

  console:
    image: skytether:latest
    command: ["serve", "console", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/console.json5",
              "--listen", "0.0.0.0:8080", "--foxglove", "0.0.0.0:8765"]
    restart: unless-stopped
    secrets:
      - { source: zenoh_console, target: /etc/skytether/console.json5 }
    depends_on: { router: { condition: service_healthy } }
    # The page has no login of its own: publish it on the host's loopback only (or behind an
    # authenticating proxy). On the bus it is the "console" user: subscribe and query, no put.
    ports:
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:8765:8765"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
    deploy:
      resources: { limits: { memory: 300M } }

volumes:
  recordings: {}

secrets:
  zenoh_router: { file: ./zenoh/router.json5 }
  zenoh_users: { file: ./zenoh/users.txt }
  zenoh_planner: { file: ./zenoh/planner.json5 }
  zenoh_vehicle: { file: ./zenoh/vehicle.json5 }
  zenoh_recorder: { file: ./zenoh/recorder.json5 }
  zenoh_console: { file: ./zenoh/console.json5 }
