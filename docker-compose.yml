# The AATC cluster in containers (docs/deploy.md): 2 routers, 2 frontends, 2 area
# pairs (active and backup apart), 2 planners on one patch-store volume, all from the
# one image `make images` builds (the role is the command).  Works with
# docker-compose 1.29 and `docker compose` v2.
#
#   make images && make compose-up        # build offline, start, wait until healthy
#   make compose-fly                      # fly a scenario from the host (aatc run --connect)
#   make compose-down                     # stop and remove everything (volumes too)
#
# Only the routers publish ports, on 127.0.0.1: drones and the bench talk to them.
# Every connection to a router is mutual TLS under the routers' ACL (docs/security.md):
# `make compose-certs` (`aatc certs --out deploy/certs --compose --embed`) issues the
# identities on the host; the one-shot `certs` service installs them into a volume.

x-node: &node
  image: ${AATC_IMAGE:-aatc:latest}
  restart: unless-stopped
  init: true
  read_only: true
  tmpfs: [/tmp]
  volumes:
    - ./deploy/cluster.compose.json5:/etc/aatc/cluster.json5:ro
    - certs:/etc/aatc/certs:ro
  networks: [aatc]

# The probe is `aatc node probe`: `aatc` imports only the command it runs (fast in a
# fresh container); the slack is for a loaded machine, where a start takes a while.
x-health: &health
  interval: 5s
  timeout: 20s
  retries: 5
  start_period: 120s

services:
  # One-shot: copies the host's certificate folder (not the CA's key: no node issues
  # identities) into the `certs` volume, owned by the nodes' user with private keys
  # 0600, whatever the host's owner of the files was.
  certs:
    image: ${AATC_IMAGE:-aatc:latest}
    restart: "no"
    user: "0:0"
    read_only: true
    network_mode: none
    entrypoint: [/bin/sh, -c]
    command:
      - >-
        test -s /src/identities.json
        || { echo "certs: no identities in ./deploy/certs (run: make compose-certs)"; exit 2; };
        find /etc/aatc/certs -mindepth 1 -delete
        && tar -C /src --exclude=./ca.key -cf - . | tar -C /etc/aatc/certs -xf -
        && chown -R 7447:7447 /etc/aatc/certs && chmod -R go-rwx /etc/aatc/certs
        && echo "certs: installed $$(ls /etc/aatc/certs/certs | wc -l) certificates"
    volumes:
      - ${AATC_CERTS_DIR:-./deploy/certs}:/src:ro
      - certs:/etc/aatc/certs

  router-1:
    <<: *node
    command: [cluster-router, --config, /etc/aatc/cluster.json5, --index, "0", --listen, tls/0.0.0.0:7447]
    ports: ["127.0.0.1:${AATC_ROUTER1_PORT:-7711}:7447"]
    depends_on: {certs: {condition: service_completed_successfully}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, router, "0"]

  router-2:
    <<: *node
    command: [cluster-router, --config, /etc/aatc/cluster.json5, --index, "1", --listen, tls/0.0.0.0:7447]
    ports: ["127.0.0.1:${AATC_ROUTER2_PORT:-7712}:7447"]
    depends_on: {certs: {condition: service_completed_successfully}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, router, "1"]

  # Both members of a pair see every input; the active is started first so that its
  # backup finds it and starts as backup.
  a1-a:
    <<: *node
    command: [backend, --config, /etc/aatc/cluster.json5, --area, a1, --role, active, --node, a1-a]
    depends_on: {router-1: {condition: service_healthy}, router-2: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, backend, a1-a]

  a1-b:
    <<: *node
    command: [backend, --config, /etc/aatc/cluster.json5, --area, a1, --role, backup, --node, a1-b]
    depends_on: {a1-a: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, backend, a1-b]

  a2-a:
    <<: *node
    command: [backend, --config, /etc/aatc/cluster.json5, --area, a2, --role, active, --node, a2-a]
    depends_on: {router-1: {condition: service_healthy}, router-2: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, backend, a2-a]

  a2-b:
    <<: *node
    command: [backend, --config, /etc/aatc/cluster.json5, --area, a2, --role, backup, --node, a2-b]
    depends_on: {a2-a: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, backend, a2-b]

  fe-1:
    <<: *node
    command: [frontend, --config, /etc/aatc/cluster.json5, --node, fe-1]
    depends_on: {a1-a: {condition: service_healthy}, a2-a: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, frontend, fe-1]

  fe-2:
    <<: *node
    command: [frontend, --config, /etc/aatc/cluster.json5, --node, fe-2]
    depends_on: {a1-a: {condition: service_healthy}, a2-a: {condition: service_healthy}}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, frontend, fe-2]

  # One-shot: fills the shared patch store (resumable: a re-run keeps finished patches).
  precompute:
    <<: *node
    restart: "no"
    command:
      - precompute
      - --bbox=-0.16,51.49,-0.10,51.53
      - --nfz
      - /etc/aatc/nfz.geojson
      - --store
      - /var/lib/aatc/store
      - --workers
      - "1"
      - --quiet
    volumes:
      - ./deploy/nfz.compose.geojson:/etc/aatc/nfz.geojson:ro
      - store:/var/lib/aatc/store

  planner-1:
    <<: *node
    command:
      [planner, --connect, tls/router-1:7447, --connect, tls/router-2:7447,
       --config, /etc/aatc/certs/zenoh/planner-1.json5,
       --store, /var/lib/aatc/store, --node, planner-1]
    volumes:
      - ./deploy/cluster.compose.json5:/etc/aatc/cluster.json5:ro
      - certs:/etc/aatc/certs:ro
      - store:/var/lib/aatc/store:ro
    depends_on:
      precompute: {condition: service_completed_successfully}
      router-1: {condition: service_healthy}
      router-2: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, planner, planner-1]

  planner-2:
    <<: *node
    command:
      [planner, --connect, tls/router-1:7447, --connect, tls/router-2:7447,
       --config, /etc/aatc/certs/zenoh/planner-2.json5,
       --store, /var/lib/aatc/store, --node, planner-2]
    volumes:
      - ./deploy/cluster.compose.json5:/etc/aatc/cluster.json5:ro
      - certs:/etc/aatc/certs:ro
      - store:/var/lib/aatc/store:ro
    depends_on:
      precompute: {condition: service_completed_successfully}
      router-1: {condition: service_healthy}
      router-2: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, python3, -m, aatc, node, probe, --config, /etc/aatc/cluster.json5, planner, planner-2]

  # `docker-compose --profile bench run --rm bench`: flies a scenario through the
  # cluster from inside the compose network and prints the report's summary.
  bench:
    <<: *node
    profiles: [bench]
    restart: "no"
    command:
      [run, /scenarios/great_london_beehive.json, --connect, tls/router-1:7447,
       --connect, tls/router-2:7447, --config, /etc/aatc/certs/zenoh/operator.json5,
       --out, /tmp/bench, --quiet]
    volumes:
      - ./scenarios:/scenarios:ro
      - certs:/etc/aatc/certs:ro
    depends_on:
      fe-1: {condition: service_healthy}
      fe-2: {condition: service_healthy}

volumes:
  store: {}
  certs: {}

networks:
  aatc: {}
