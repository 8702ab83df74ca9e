# `docker compose up`: the same demo as `make up` — the server, a simulated fleet that reaches it
# only over UDP by service name, and a one-shot pilot that takes the fleet off in formation.
# Every setting is an environment variable (DUMBDRONE_* for the server, see README.md).
services:
  server:
    build: .
    image: dumbdrone:latest
    command: ["dumbdrone", "serve", "--no-console"]
    environment:
      DUMBDRONE_UDP_PORT: "14444"
      DUMBDRONE_HTTP_PORT: "8000"
      DUMBDRONE_VISER_PORT: "8080"
      DUMBDRONE_LATENCY_MS: "${DUMBDRONE_LATENCY_MS:-0}"
      DUMBDRONE_JITTER_MS: "${DUMBDRONE_JITTER_MS:-0}"
      DUMBDRONE_LOSS_PCT: "${DUMBDRONE_LOSS_PCT:-0}"
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:14444:14444/udp"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2)"]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 10s

  sim:
    build: .
    image: dumbdrone:latest
    depends_on:
      server:
        condition: service_healthy
    environment:
      DRONES: "${DUMBDRONE_DRONES:-4}"
      AIRFRAME: "${DUMBDRONE_AIRFRAME:-quad}"
    command: ["sh", "-c", "exec dumbdrone sim --drones \"$$DRONES\" --airframe \"$$AIRFRAME\" --server server:14444"]

  pilot:
    build: .
    image: dumbdrone:latest
    depends_on:
      server:
        condition: service_healthy
    environment:
      DRONES: "${DUMBDRONE_DRONES:-4}"
    command: ["sh", "-c", "exec dumbdrone up --attach http://server:8000 --drones \"$$DRONES\""]
    restart: "no"
