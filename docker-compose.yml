# `docker compose up`: the same demo as `make up` — the server, a simulated fleet that reaches it
# only over UDP by service name, and a one-shot pilot that takes the fleet off in formation.
# One image, built by the server's service and used by the other two.
#
# The operator API's token, DUMBDRONE_API_TOKEN, comes from the environment or from .env beside
# this file (`make token` writes one there once); the server requires it, the pilot sends it, and
# the console opens at http://127.0.0.1:8000/#token=<it> (the pilot prints that address).
# DUMBDRONE_HTTP_PORT, DUMBDRONE_VISER_PORT and DUMBDRONE_UDP_PORT choose the host's ports;
# DUMBDRONE_DRONES, DUMBDRONE_AIRFRAME and the impairment variables pass through (see README.md).
x-token: &token
  DUMBDRONE_API_TOKEN: "${DUMBDRONE_API_TOKEN:?is not set: run `make token` (it writes one to .env)}"

services:
  server:
    build:
      context: .
      args:
        BASE_IMAGE: "${DUMBDRONE_BASE_IMAGE:-python:3.11-slim}"
    image: dumbdrone:latest
    init: true
    command: ["dumbdrone", "serve", "--no-console"]
    environment:
      <<: *token
      DUMBDRONE_UDP_PORT: "14444"
      DUMBDRONE_HTTP_PORT: "8000"
      DUMBDRONE_VISER_PORT: "8080"
      DUMBDRONE_CONSOLE_URL: "http://127.0.0.1:${DUMBDRONE_HTTP_PORT:-8000}"
      DUMBDRONE_LATENCY_MS: "${DUMBDRONE_LATENCY_MS:-0}"
      DUMBDRONE_JITTER_MS: "${DUMBDRONE_JITTER_MS:-0}"
      DUMBDRONE_LOSS_PCT: "${DUMBDRONE_LOSS_PCT:-0}"
    ports:
      - "127.0.0.1:${DUMBDRONE_HTTP_PORT:-8000}:8000"
      - "127.0.0.1:${DUMBDRONE_VISER_PORT:-8080}:8080"
      - "127.0.0.1:${DUMBDRONE_UDP_PORT:-14444}:14444/udp"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2)"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 10s

  sim:
    image: dumbdrone:latest
    init: true
    depends_on:
      server:
        condition: service_healthy
    environment:
      DRONES: "${DUMBDRONE_DRONES:-4}"
      AIRFRAME: "${DUMBDRONE_AIRFRAME:-quad}"
    command: ["sh", "-c", "exec dumbdrone sim --drones \"$$DRONES\" --airframe \"$$AIRFRAME\" --server server:14444"]

  pilot:
    image: dumbdrone:latest
    init: true
    depends_on:
      server:
        condition: service_healthy
    environment:
      <<: *token
      DUMBDRONE_DRONES: "${DUMBDRONE_DRONES:-4}"
    command: ["dumbdrone", "up", "--attach", "http://server:8000"]
    restart: "no"
