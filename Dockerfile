# One image for the three services of docker-compose.yml: the control server, the simulator and
# the pilot. The base is an argument, so a machine that cannot pull python:3.11-slim can build on a
# stand-in of its own (see .ci/compose); any Debian-like image with python, pip and apt will do.
ARG BASE_IMAGE=python:3.11-slim

# The project's wheel, its C modules (the report parser, the motor encoder, the mmsg shim) built
# here: gcc never reaches the final image.
FROM ${BASE_IMAGE} AS wheel
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY protocol ./protocol
COPY app ./app
COPY sim ./sim
COPY web ./web
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM ${BASE_IMAGE}
# The dependencies first, in a layer of their own: a change of the sources leaves it cached.
COPY pyproject.toml /tmp/pyproject.toml
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install --no-cache-dir -r /tmp/requirements.txt \
    && rm /tmp/pyproject.toml /tmp/requirements.txt \
    && useradd --create-home dumbdrone
# The package is installed, not copied: no source tree lies beside the working directory to shadow
# it. The numba kernels are compiled once here, into a cache the server's user may read and
# extend, so a container starts warm.
ENV NUMBA_CACHE_DIR=/var/cache/dumbdrone/numba
COPY --from=wheel /wheels /tmp/wheels
RUN pip install --no-cache-dir --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels \
    && cd / && python -m app.engine.warmup \
    && chown -R dumbdrone /var/cache/dumbdrone
USER dumbdrone
WORKDIR /home/dumbdrone

# Inside a container the listeners must face the container network; the compose file publishes
# them on the host's loopback only.
ENV DUMBDRONE_UDP_HOST=0.0.0.0 \
    DUMBDRONE_HTTP_HOST=0.0.0.0 \
    DUMBDRONE_VISER_HOST=0.0.0.0
EXPOSE 8000 8080 14444/udp
CMD ["dumbdrone", "serve", "--no-console"]
