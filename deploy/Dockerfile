# One image for every AATC role: the role is the command (`aatc cluster-router ...`,
# `aatc frontend ...`, `aatc backend ...`, `aatc planner ...`, `aatc run ...`).
#
# Built offline by `make images` (deploy/build-images.sh): the build context is the
# wheelhouse the host downloaded (.cache/wheelhouse: deps/ and aatc/), so nothing
# is fetched here.  BASE_IMAGE is any Debian-like image with python3 >= 3.11 and
# its venv module: python:3.11-slim where a registry can be reached, or the local
# debootstrapped aatc-base:bookworm where none can (docs/deploy.md).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    NUMBA_CACHE_DIR=/tmp/numba \
    PATH=/opt/aatc/bin:$PATH

# The dependencies first, in their own layer: it survives every change to the code.
COPY deps/ /tmp/wheels/
RUN python3 -m venv /opt/aatc \
 && /opt/aatc/bin/pip install --no-index --find-links /tmp/wheels /tmp/wheels/*.whl \
 && rm -rf /tmp/wheels \
 # Lean: the libraries' own test suites (about 70 MB) are never imported here.
 && find /opt/aatc/lib/python3*/site-packages -depth -type d -name tests -prune -exec rm -rf {} +

COPY aatc/ /tmp/aatc-wheel/
RUN /opt/aatc/bin/pip install --no-index --no-deps /tmp/aatc-wheel/*.whl \
 && rm -rf /tmp/aatc-wheel \
 && useradd --system --uid 7447 --home-dir /var/lib/aatc --create-home aatc \
 && mkdir -p /var/lib/aatc/store && chown aatc /var/lib/aatc/store

# The planners' numba kernels, compiled once here rather than by every container at its
# first environment load (a minute of CPU per member, while the operator's request
# waits).  The root filesystem is read-only at run time and numba needs a writable
# cache, so the entry point copies these into NUMBA_CACHE_DIR (a tmpfs) before `aatc`.
RUN NUMBA_CACHE_DIR=/opt/aatc/numba-cache /opt/aatc/bin/python -m aatc.planning.warmup \
 && chmod -R a+rX /opt/aatc/numba-cache \
 && printf '%s\n' '#!/bin/sh' \
      'if [ -d /opt/aatc/numba-cache ] && mkdir -p "$NUMBA_CACHE_DIR" 2>/dev/null; then' \
      '  cp -R /opt/aatc/numba-cache/. "$NUMBA_CACHE_DIR"/ 2>/dev/null || true' \
      'fi' \
      'exec aatc "$@"' > /opt/aatc/bin/aatc-container \
 && chmod 755 /opt/aatc/bin/aatc-container

USER aatc
WORKDIR /var/lib/aatc
ENTRYPOINT ["aatc-container"]
CMD ["--help"]
