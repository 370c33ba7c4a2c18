#!/usr/bin/env bash
# Waits until every long-running container of the compose project is healthy (the
# one-shots `certs` and `precompute` must have exited 0).  On a container that exits or stays
# unhealthy it prints that container's last log lines and fails.
#   deploy/compose-wait.sh [TIMEOUT_S]      (COMPOSE=docker-compose by default)
set -euo pipefail
cd "$(dirname "$0")/.."
COMPOSE=${COMPOSE:-docker-compose}
timeout_s=${1:-300}
deadline=$((SECONDS + timeout_s))
while :; do
  ids=$($COMPOSE ps -q)
  [ -n "$ids" ] || { echo "compose-wait: no containers (run make compose-up)" >&2; exit 1; }
  pending=() failed=()
  while read -r name state health code; do
    name=${name#/}
    case "$name" in
      *precompute*|*[-_]certs[-_]*)
        [ "$state" = exited ] && [ "$code" = 0 ] && continue
        [ "$state" = exited ] && failed+=("$name") || pending+=("$name") ;;
      *)
        [ "$health" = healthy ] && continue
        if [ "$state" = exited ] || [ "$state" = restarting ]; then failed+=("$name"); else pending+=("$name:$health"); fi ;;
    esac
  done < <(docker inspect -f '{{.Name}} {{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}} {{.State.ExitCode}}' $ids)
  if [ "${#failed[@]}" -gt 0 ]; then
    for c in "${failed[@]}"; do echo "compose-wait: $c exited or is restarting; its log ends:" >&2; docker logs --tail 5 "$c" 2>&1 | sed 's/^/  /' >&2; done
    exit 1
  fi
  if [ "${#pending[@]}" -eq 0 ]; then echo "compose-wait: all $(echo "$ids" | wc -w) containers healthy"; exit 0; fi
  if [ "$SECONDS" -ge "$deadline" ]; then echo "compose-wait: not healthy after ${timeout_s}s: ${pending[*]}" >&2; exit 1; fi
  sleep 2
done
