#!/usr/bin/env bash
# Builds the AATC image without a container registry (docs/deploy.md):
#   1. a local base image: debootstrap a minimal Debian bookworm with python3 into a
#      folder and `docker import` it (skipped when BASE_IMAGE is set, e.g. to
#      python:3.11-slim on a machine that can pull);
#   2. a wheelhouse of every Python dependency, built on the host from PyPI, so the
#      image build itself needs no network;
#   3. `docker build` of deploy/Dockerfile on that base, offline.
# Idempotent and cached: each step is skipped when its output is already there
# and up to date, so a second run takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-.venv/bin/python}
CACHE=${AATC_CACHE:-.cache}
SUITE=${DEBIAN_SUITE:-bookworm}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
LOCAL_BASE=aatc-base:$SUITE
BASE_IMAGE=${BASE_IMAGE:-}
IMAGE=${AATC_IMAGE:-aatc:latest}
WHEELS=$CACHE/wheelhouse
export DOCKER_BUILDKIT=${DOCKER_BUILDKIT:-0}

say() { printf 'make images: %s\n' "$*"; }
die() { printf 'make images: %s\n' "$*" >&2; exit 1; }

command -v docker >/dev/null || die "docker is not installed"
docker info >/dev/null 2>&1 || die "no Docker engine answers (is dockerd running, may you use it?)"

mkdir -p "$CACHE"

# 1. The base image.
if [ -z "$BASE_IMAGE" ]; then
  BASE_IMAGE=$LOCAL_BASE
  if docker image inspect "$LOCAL_BASE" >/dev/null 2>&1; then
    say "base $LOCAL_BASE present"
  else
    command -v debootstrap >/dev/null || die "debootstrap is needed for the local base image (apt-get install debootstrap), or set BASE_IMAGE=python:3.11-slim"
    [ "$(id -u)" = 0 ] || die "debootstrap must run as root (or set BASE_IMAGE=python:3.11-slim)"
    root=$(mktemp -d "${TMPDIR:-/tmp}/aatc-rootfs.XXXXXX")
    trap 'rm -rf "$root"' EXIT
    say "debootstrap $SUITE into $root (a few minutes the first time)"
    # python3-venv brings ensurepip, so the Dockerfile's `python3 -m venv` works on
    # this base as on python:3.11-slim; libgomp1 is numba's/scipy's OpenMP runtime.
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
      "$SUITE" "$root" "$MIRROR" >"$CACHE/debootstrap.log" 2>&1 \
      || { tail -20 "$CACHE/debootstrap.log" >&2; die "debootstrap failed (log: $CACHE/debootstrap.log)"; }
    # Lean: no apt lists, docs, man pages or locales beyond C in the image.
    rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin "$root"/var/cache/apt/archives/*.deb \
      "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/info/*
    tar -C "$root" -c . | docker import \
      -c 'ENV LANG=C.UTF-8 PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      -c 'CMD ["/bin/bash"]' - "$LOCAL_BASE" >/dev/null
    rm -rf "$root"; trap - EXIT
    rm -f "$CACHE/debootstrap.log"
    say "imported $LOCAL_BASE"
  fi
fi

# 2. The wheelhouse: every dependency of the package (no test extras) and the package.
mkdir -p "$WHEELS/deps" "$WHEELS/aatc"
deps_stamp=$WHEELS/deps/.stamp
if [ ! -f "$deps_stamp" ] || [ pyproject.toml -nt "$deps_stamp" ]; then
  say "downloading the dependency wheels into $WHEELS/deps"
  rm -f "$WHEELS"/deps/*.whl
  "$PYTHON" -m pip wheel --quiet --wheel-dir "$WHEELS/deps" . 2>"$CACHE/wheel.log" \
    || { cat "$CACHE/wheel.log" >&2; die "cannot download the dependency wheels"; }
  rm -f "$WHEELS"/deps/aatc-*.whl
  touch "$deps_stamp"
else
  say "dependency wheels up to date"
fi
# The package's wheel, rebuilt only when its sources change (a wheel's bytes differ
# at every build, so the sources' hash, not the wheel's, decides).
src_stamp=$WHEELS/aatc/.stamp
src_hash=$(find services pyproject.toml -type f -not -path '*/__pycache__/*' -not -name '*.pyc' \
  -not -path '*.egg-info/*' -print0 | LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum | cut -c1-16)
if [ ! -f "$src_stamp" ] || [ "$(cat "$src_stamp")" != "$src_hash" ] || ! ls "$WHEELS"/aatc/*.whl >/dev/null 2>&1; then
  say "building the aatc wheel"
  rm -f "$WHEELS"/aatc/*.whl
  "$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$WHEELS/aatc" . 2>"$CACHE/wheel.log" \
    || { cat "$CACHE/wheel.log" >&2; die "cannot build the aatc wheel"; }
  printf '%s\n' "$src_hash" >"$src_stamp"
else
  say "aatc wheel up to date"
fi

# 3. The image, offline, on that base.  Docker's layer cache makes an unchanged
# rebuild take seconds; the stamp records what it was built from.
img_stamp=$CACHE/image.stamp
want="$IMAGE $BASE_IMAGE $src_hash $(cat deploy/Dockerfile | sha256sum | cut -c1-16) $(ls "$WHEELS"/deps | sha256sum | cut -c1-16)"
if [ -f "$img_stamp" ] && [ "$(cat "$img_stamp")" = "$want" ] && docker image inspect "$IMAGE" >/dev/null 2>&1; then
  say "image $IMAGE up to date"
  exit 0
fi
say "docker build $IMAGE on $BASE_IMAGE"
old_id=$(docker image inspect -f '{{.Id}}' "$IMAGE" 2>/dev/null || true)
docker build --network none --quiet --force-rm --build-arg "BASE_IMAGE=$BASE_IMAGE" \
  -f deploy/Dockerfile -t "$IMAGE" "$WHEELS" >/dev/null
printf '%s\n' "$want" >"$img_stamp"
# The previous build, now untagged, would linger as a dangling image: remove it
# unless a container still uses it.
if [ -n "$old_id" ] && [ "$old_id" != "$(docker image inspect -f '{{.Id}}' "$IMAGE")" ]; then
  docker rmi "$old_id" >/dev/null 2>&1 || true
fi
say "built $IMAGE ($(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%d MB", $1/1e6}'))"
