# floodswarm: a whole mission as containers (docs/compose.md).
#
#   docker compose up --build --scale uav=6      # Compose v2
#   docker-compose up --build --scale uav=6      # Debian's Compose v1 (1.29 or later)
#
# Where no image registry is reachable, build the image first with docker/build-local.sh
# (a Debian base from Debian's packages, the project from a wheelhouse), then `up` without
# --build. Settings by environment variable: UAV_SLOTS (identities made, the most UAVs:
# 8), STEPS, SPEEDUP, SEED, START_IN, START_CELLS, GROUND_PORT, DASHBOARD_PORT and
# DASHBOARD_BIND (the web dashboard: http://127.0.0.1:8080/ by default; DASHBOARD_BIND=0.0.0.0
# shows it to a tablet on the LAN), FLOODSWARM_OPERATOR_TOKEN (set it to enable the
# dashboard's controls; unset, the dashboard is read-only).
#
# Secured by default: the `keys` service runs `swarm keys init --slots $UAV_SLOTS` into the
# `keys` volume once (a mission CA, a certificate and a signing key per node, uav1..uavN
# among them); every link is then mutual TLS and every payload signed (docs/security.md).
#
# One `uav` service, scaled: each container claims a free identity slot at start
# (`swarm agent --claim`, a file in the `claims` volume named by its host name, which it
# keeps across restarts), with its own data folder /data/<id> and the slot's start cell.
# It connects to the ground only; the ground's gossip names the other UAVs' mesh
# addresses and it links to each (`--autoconnect`; docs/bus.md, "Discovery").
#
# Two networks: `ground-link` joins the ground, the world and every UAV (the radio
# link to the ground); `mesh` joins the UAVs only (their link to each other). A UAV
# listens only on its mesh address (`--mesh-listen`: its own among the `uav-mesh` alias's),
# so the links the UAVs make to each other are on the mesh. Cutting one UAV's ground link
# (`docker network disconnect <project>_ground-link <container>`) makes its traffic go
# through the other UAVs' routers.
#
# The `cluster` profile adds a Dask scheduler and workers (one single-threaded worker per
# container) on a network of their own, `cluster`, and the ground runs its ensemble and its
# re-fits there when SCHEDULER names the scheduler (docs/scale.md):
#
#   SCHEDULER=tcp://scheduler:8786 docker-compose --profile cluster up --scale worker=4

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

services:
  keys:
    <<: *floodswarm
    restart: "no"
    command: >-
      keys init --mission compose --out /keys/compose --slots ${UAV_SLOTS:-8} --world world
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
      # the Dask scheduler of the `cluster` profile (tcp://scheduler:8786); empty: local threads
      FLOODSWARM_SCHEDULER: ${SCHEDULER:-}
    volumes: ["ground-data:/data/ground", "keys:/keys:ro"]
    networks: [ground-link, cluster]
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
      world --mission compose --connect tls/ground:7447
      --scenario canyon --truth-seed ${SEED:-0} --first-step 15 --steps ${STEPS:-20}
      --time-scale ${SPEEDUP:-30} --start-in ${START_IN:-60} --out /data/world
      --bus-config /keys/compose/world/bus.json5 --json
    volumes: ["world-data:/data/world", "keys:/keys:ro"]
    networks: [ground-link]
    depends_on:
      ground: {condition: service_healthy}

  uav:
    <<: *floodswarm
    # START_CELLS: the start of each slot in order (the sim's spread starts of the canyon at
    # step 15, 2026-12-22), repeated when there are more slots
    command: >-
      agent --claim /keys/compose --claims-dir /claims --mission compose
      --data-dir /data/{id} --start-cells "${START_CELLS:-27,3 19,8 25,24 29,11 20,31 21,17 30,31 15,43}"
      --mesh-listen tls/uav-mesh:7448 --autoconnect --connect tls/ground:7447
      --clock-timeout 600 --json
    volumes: ["uav-data:/data", "claims:/claims", "keys:/keys:ro"]
    networks:
      ground-link: {}
      mesh: {aliases: [uav-mesh]}
    depends_on:
      ground: {condition: service_healthy}

  # the `cluster` profile: a Dask scheduler and `--scale worker=N` workers for the ground's
  # model runs. Plain TCP on the `cluster` network, which joins only the ground, the
  # scheduler and the workers and reaches nothing outside (internal).
  scheduler:
    <<: *floodswarm
    profiles: [cluster]
    entrypoint: ["dask"]
    command: scheduler --port 8786 --no-dashboard
    networks: [cluster]
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 8786), 2)"]
      interval: 5s
      timeout: 3s
      retries: 60

  worker:
    <<: *floodswarm
    profiles: [cluster]
    entrypoint: ["dask"]
    # one thread: a member is single-threaded numba; scale the service for more
    command: worker tcp://scheduler:8786 --nthreads 1 --no-dashboard
    networks: [cluster]
    depends_on:
      scheduler: {condition: service_healthy}

networks:
  ground-link: {}
  mesh: {}
  cluster: {internal: true}

volumes:
  ground-data: {}
  world-data: {}
  uav-data: {}
  claims: {}
  keys: {}
