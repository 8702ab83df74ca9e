# One image for both services of docker-compose.yml: the control server and the simulator.
FROM python:3.11-slim

WORKDIR /opt/dumbdrone
COPY pyproject.toml setup.py README.md ./
COPY protocol ./protocol
COPY app ./app
COPY sim ./sim
COPY web ./web
# gcc builds the C modules setup.py lists (the report parser, the motor encoder, the mmsg shim),
# then leaves the image. The numba kernels are compiled once here, into a cache the server's user
# may read and extend, so a container starts warm.
ENV NUMBA_CACHE_DIR=/var/cache/dumbdrone/numba
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install --no-cache-dir . \
    && apt-get purge -y gcc libc6-dev && apt-get autoremove -y && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home dumbdrone \
    && cd / && python -m app.engine.warmup \
    && chown -R dumbdrone /var/cache/dumbdrone
USER dumbdrone

# Inside a container the listeners must face the container network; the compose file publishes
# them on the host's loopback only.
ENV DUMBDRONE_UDP_HOST=0.0.0.0 \
    DUMBDRONE_HTTP_HOST=0.0.0.0 \
    DUMBDRONE_VISER_HOST=0.0.0.0
EXPOSE 8000 8080 14444/udp
CMD ["dumbdrone", "serve", "--no-console"]
