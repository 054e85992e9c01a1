# The Skytether stack around an Eclipse Zenoh router.
#   docker compose -f deploy/compose.yaml up --build --scale planner=2
# Services connect in client mode with their own user (deploy/zenoh/*.json5); the router
# authenticates them (users.txt) and enforces the ACL of router.json5.
name: skytether
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
      - ./zenoh/users.txt:/etc/zenoh/users.txt:ro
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
    depends_on: { router: { condition: service_healthy } }
    healthcheck:
      test: ["CMD", "skytether", "status", "--connect", "tcp/router:7447",
             "--config", "/etc/skytether/client.json5"]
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
    depends_on: { router: { condition: service_healthy }, planner: { condition: service_started } }
    deploy:
      resources: { limits: { memory: 300M } }

  recorder:
    image: skytether:latest
    command: ["serve", "recorder", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/recorder.json5", "--out", "/data"]
    volumes:
      - recordings:/data
    depends_on: { router: { condition: service_healthy } }
    stop_grace_period: 20s

  console:
    image: skytether:latest
    command: ["serve", "console", "--connect", "tcp/router:7447",
              "--config", "/etc/skytether/console.json5",
              "--listen", "0.0.0.0:8080", "--foxglove", "0.0.0.0:8765"]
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
