#!/usr/bin/env bash
# Installs `docker compose` (v2, the Docker CLI plugin) where only Debian bookworm's
# docker-compose 1.29 is packaged: the plugin binary is taken from Debian trixie's
# docker-compose package (a static Go program; it needs only libc >= 2.34) and put in
# /usr/local/lib/docker/cli-plugins, beside, not over, the 1.29 tool.  Needs root and
# Debian's package mirror; does nothing when `docker compose` already works.
#   deploy/install-compose-v2.sh
set -euo pipefail
if docker compose version >/dev/null 2>&1; then
  echo "install-compose-v2: $(docker compose version)"
  exit 0
fi
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
PLUGINS=/usr/local/lib/docker/cli-plugins
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/lists/partial" "$work/cache/archives/partial"
echo "deb $MIRROR trixie main" >"$work/sources.list"
apt_opts=(-o "Dir::Etc::SourceList=$work/sources.list" -o Dir::Etc::SourceParts=/dev/null
  -o "Dir::State::Lists=$work/lists" -o "Dir::Cache=$work/cache" -o APT::Sandbox::User=root)
apt-get "${apt_opts[@]}" update -qq
version=$(apt-cache "${apt_opts[@]}" madison docker-compose | awk '$3 ~ /^2\./ {print $3; exit}')
[ -n "$version" ] || { echo "install-compose-v2: no docker-compose 2.x in trixie at $MIRROR" >&2; exit 1; }
(cd "$work" && apt-get "${apt_opts[@]}" download "docker-compose=$version" >/dev/null)
dpkg-deb -x "$work"/docker-compose_*.deb "$work/x"
install -D -m 0755 "$work/x/usr/libexec/docker/cli-plugins/docker-compose" "$PLUGINS/docker-compose"
echo "install-compose-v2: $(docker compose version)"
