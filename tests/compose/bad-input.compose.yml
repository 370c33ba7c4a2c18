# Services that must not come up, for the bad-input test of tests/compose/test_compose.py:
# used as a second file over docker-compose.yml (`-f docker-compose.yml -f THIS`), in the
# profile `bad-input`, so a plain `up` never starts them.  Each should exit at once with a
# one-line reason in its log.
x-bad: &bad
  image: ${AATC_IMAGE:-aatc:latest}
  profiles: [bad-input]
  restart: "no"
  init: true
  read_only: true
  tmpfs: [/tmp]

services:
  # A cluster config whose router address resolves to nothing.
  fe-wrong-router:
    <<: *bad
    networks: [aatc]
    volumes:
      - "${AATC_BAD_CONFIG:?the test sets AATC_BAD_CONFIG}:/etc/aatc/cluster.json5:ro"
      - certs:/etc/aatc/certs:ro
    command: [frontend, --config, /etc/aatc/cluster.json5, --node, fe-1]

  # A second router in router-1's network namespace, on the port router-1 already holds.
  router-port-taken:
    <<: *bad
    network_mode: "service:router-1"
    volumes:
      - "${AATC_CLUSTER_CONFIG:?the test sets AATC_CLUSTER_CONFIG}:/etc/aatc/cluster.json5:ro"
      - certs:/etc/aatc/certs:ro
    command: [cluster-router, --config, /etc/aatc/cluster.json5, --index, "0", --listen, tls/0.0.0.0:7447]

  # A router whose published host port another process already listens on.
  router-host-port-taken:
    <<: *bad
    networks: [aatc]
    ports: ["127.0.0.1:${AATC_TAKEN_PORT:?the test sets AATC_TAKEN_PORT}:7447"]
    volumes:
      - "${AATC_CLUSTER_CONFIG:?the test sets AATC_CLUSTER_CONFIG}:/etc/aatc/cluster.json5:ro"
      - certs:/etc/aatc/certs:ro
    command: [cluster-router, --config, /etc/aatc/cluster.json5, --index, "0", --listen, tls/0.0.0.0:7447]
