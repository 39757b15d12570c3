# floodswarm: a whole mission as containers (docs/compose.md).
#
#   docker compose up --build            # Compose v2
#   docker-compose up --build            # Debian's Compose v1 (1.27 or later)
#
# Where no image registry is reachable, build the image first with docker/build-local.sh
# (a Debian base from Debian's packages, the project from a wheelhouse), then `up` without
# --build. Settings by environment variable: STEPS, SPEEDUP, SEED, START_IN, GROUND_PORT,
# DASHBOARD_PORT and DASHBOARD_BIND (the web dashboard: http://127.0.0.1:8080/ by default;
# DASHBOARD_BIND=0.0.0.0 shows it to a tablet on the LAN), FLOODSWARM_OPERATOR_TOKEN (set it
# to enable the dashboard's controls; unset, the dashboard is read-only).
#
# Secured by default: the `keys` service runs `swarm keys init` into the `keys` volume once
# (a mission CA, a certificate and a signing key per node); every link is then mutual TLS and
# every payload signed (docs/security.md). Add a UAV to the keys command's --agents too.
#
# Two networks: `ground-link` joins the ground station, the world and every UAV (the radio
# link to the ground); `mesh` joins the UAVs only (their link to each other). Cutting one
# UAV's ground link (`docker network disconnect <project>_ground-link <container>`) makes
# its traffic go through the other UAVs' routers. Add a UAV by copying a uavN service:
# a new id, a start cell, its own volume, and connect endpoints to the UAVs before it.

x-floodswarm: &floodswarm
  image: ${FLOODSWARM_IMAGE:-floodswarm:latest}
  build:
    context: .
    dockerfile: docker/Dockerfile
    args:
      BASE: ${FLOODSWARM_BASE:-python:3.11-slim-bookworm}
  environment:
    SWARM_LOG: info
  restart: on-failure

x-agent-health: &agent-health
  test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7448), 2)"]
  interval: 5s
  timeout: 3s
  retries: 30

services:
  keys:
    <<: *floodswarm
    restart: "no"
    command: >-
      keys init --mission compose --out /keys/compose --agents uav1,uav2,uav3 --world world
      --if-missing
    volumes: ["keys:/keys"]
    network_mode: none

  ground:
    <<: *floodswarm
    command: >-
      ground --mission compose --listen tls/0.0.0.0:7447 --data-dir /data/ground
      --dashboard 0.0.0.0:8080 --bus-config /keys/compose/ground/bus.json5 --json
    environment:
      SWARM_LOG: info
      FLOODSWARM_OPERATOR_TOKEN: ${FLOODSWARM_OPERATOR_TOKEN:-}
    volumes: ["ground-data:/data/ground", "keys:/keys:ro"]
    networks: [ground-link]
    ports:
      - "${GROUND_PORT:-7447}:7447"
      - "${DASHBOARD_BIND:-127.0.0.1}:${DASHBOARD_PORT:-8080}:8080"
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2)"]
      interval: 5s
      timeout: 3s
      retries: 60
    depends_on:
      keys: {condition: service_completed_successfully}

  world:
    <<: *floodswarm
    command: >-
      world --mission compose --listen tls/0.0.0.0:7450 --connect tls/ground:7447
      --scenario canyon --truth-seed ${SEED:-0} --first-step 15 --steps ${STEPS:-20}
      --time-scale ${SPEEDUP:-30} --start-in ${START_IN:-60} --out /data/world
      --bus-config /keys/compose/world/bus.json5 --json
    volumes: ["world-data:/data/world", "keys:/keys:ro"]
    networks: [ground-link]
    depends_on:
      ground: {condition: service_healthy}

  uav1:
    <<: *floodswarm
    command: >-
      agent --id uav1 --mission compose --listen tls/0.0.0.0:7448 --data-dir /data/uav1
      --bus-config /keys/compose/uav1/bus.json5
      --start-cell 27,12 --clock-timeout 600 --connect tls/ground:7447 --json
    volumes: ["uav1-data:/data/uav1", "keys:/keys:ro"]
    networks:
      ground-link: {}
      mesh: {aliases: [uav1-mesh]}
    healthcheck: *agent-health
    depends_on:
      ground: {condition: service_healthy}

  uav2:
    <<: *floodswarm
    command: >-
      agent --id uav2 --mission compose --listen tls/0.0.0.0:7448 --data-dir /data/uav2
      --bus-config /keys/compose/uav2/bus.json5
      --start-cell 27,30 --clock-timeout 600 --connect tls/ground:7447
      --connect tls/uav1-mesh:7448 --json
    volumes: ["uav2-data:/data/uav2", "keys:/keys:ro"]
    networks:
      ground-link: {}
      mesh: {aliases: [uav2-mesh]}
    healthcheck: *agent-health
    depends_on:
      ground: {condition: service_healthy}

  uav3:
    <<: *floodswarm
    command: >-
      agent --id uav3 --mission compose --listen tls/0.0.0.0:7448 --data-dir /data/uav3
      --bus-config /keys/compose/uav3/bus.json5
      --start-cell 20,22 --clock-timeout 600 --connect tls/ground:7447
      --connect tls/uav1-mesh:7448 --connect tls/uav2-mesh:7448 --json
    volumes: ["uav3-data:/data/uav3", "keys:/keys:ro"]
    networks:
      ground-link: {}
      mesh: {aliases: [uav3-mesh]}
    healthcheck: *agent-health
    depends_on:
      ground: {condition: service_healthy}

networks:
  ground-link: {}
  mesh: {}

volumes:
  ground-data: {}
  world-data: {}
  uav1-data: {}
  uav2-data: {}
  uav3-data: {}
  keys: {}
