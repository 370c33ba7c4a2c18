# docker-compose.yml as a region cluster (docs/deploy.md, "A region in containers"): the
# same containers, configured by deploy/cluster.compose-region.json5 (the Thames Valley,
# 61 km x 29 km, in the file's two areas, each planning by its share of the airspace
# deploy/airspace.region.geojson), with the planners' store made from that airspace on the
# first start.  Laid over the main file (both compose tools merge mounts by their path in
# the container):
#
#   make compose-region-up      # COMPOSE_FILE=docker-compose.yml:deploy/compose.region.yml
#   make compose-region-fly     # scenarios/region/thames_valley.json from the host
#   make compose-down

x-region: &region
  volumes:
    - ./deploy/cluster.compose-region.json5:/etc/aatc/cluster.json5:ro
    - ./deploy/airspace.region.geojson:/etc/aatc/airspace.region.geojson:ro

services:
  router-1: *region
  router-2: *region
  a1-a: *region
  a1-b: *region
  a2-a: *region
  a2-b: *region
  fe-1: *region
  fe-2: *region
  planner-1: *region
  planner-2: *region

  # One-shot: the store from the region's airspace plus the fence round the region, over
  # the region (`aatc cluster store`; progress in `docker-compose logs precompute`; a
  # re-run keeps finished patches).
  precompute:
    volumes:
      - ./deploy/cluster.compose-region.json5:/etc/aatc/cluster.json5:ro
      - ./deploy/airspace.region.geojson:/etc/aatc/airspace.region.geojson:ro
      - store:/var/lib/aatc/store
    command: [cluster, store, --config, /etc/aatc/cluster.json5]

  bench:
    command:
      [run, /scenarios/region/thames_valley.json, --connect, tls/router-1:7447,
       --connect, tls/router-2:7447, --config, /etc/aatc/certs/zenoh/operator.json5,
       --out, /tmp/bench, --quiet]
    volumes:
      - ./scenarios:/scenarios:ro
      - certs:/etc/aatc/certs:ro
