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

USER aatc
WORKDIR /var/lib/aatc
ENTRYPOINT ["aatc"]
CMD ["--help"]
