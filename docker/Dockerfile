# The floodswarm image: one image for every role (ground, world, agent); the command picks it.
#
#   docker compose build                       # where a registry is reachable
#   docker/build-local.sh                      # where none is (a Debian base built locally)
#
# BASE must provide python3 (3.11+) with venv; the default is the public Python image.
# Classic-builder syntax only (no BuildKit features): Docker 20.10 and later build it.
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}
ENV PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python3 -m venv /opt/floodswarm
# a wheelhouse from docker/build-local.sh when there is one (else empty: install from PyPI)
COPY docker/wheelhouse/ /wheels/
COPY pyproject.toml README.md /src/
COPY swarm /src/swarm
COPY ground_station /src/ground_station
COPY agents /src/agents
RUN if ls /wheels/floodswarm-*.whl >/dev/null 2>&1; then \
        /opt/floodswarm/bin/pip install --no-index --find-links /wheels "floodswarm[cluster]"; \
    else \
        /opt/floodswarm/bin/pip install "/src[cluster]"; \
    fi \
    && rm -rf /wheels /src
ENV PATH=/opt/floodswarm/bin:$PATH
# the planners' numba kernels compiled into the image once (about 40 s), not in every container
RUN python -c "from swarm.sensing.warmup import warm_up; print(f'numba warm-up: {warm_up():.1f} s')"
WORKDIR /data
ENTRYPOINT ["swarm"]
CMD ["--help"]
