# Three telesdm roles and a zenohd router. Configure with environment variables (or an .env file):
#   TELESDM_ROBOT    robot id, the key prefix telesdm/<robot>/        (default pa10)
#   ZENOH_ENDPOINT   where the telesdm processes reach the router      (default tcp/zenohd:7447)
#   ZENOH_CONFIG     a Zenoh JSON5 file inside the container (TLS, user/password); see README
#   VIEWER_PORT      host port of the browser viewer, on 127.0.0.1     (default 8080)
# Build: docker compose -f docker/compose.yaml build ; run: docker compose -f docker/compose.yaml up
name: telesdm

x-telesdm: &telesdm
  image: telesdm:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: unless-stopped
  depends_on: [zenohd]
  volumes:
    - telesdm-cache:/home/telesdm/.cache/telesdm
    - ./zenoh:/etc/telesdm/zenoh:ro
  environment: &telesdm-env
    TELESDM_ROBOT: ${TELESDM_ROBOT:-pa10}
    ZENOH_ENDPOINT: ${ZENOH_ENDPOINT:-tcp/zenohd:7447}
    ZENOH_CONFIG: ${ZENOH_CONFIG:-/etc/telesdm/zenoh/client.json5}

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh:/etc/zenoh:ro
    ports:
      - "7447:7447"

  server:
    <<: *telesdm
    command: ["server", "--robot", "${TELESDM_ROBOT:-pa10}", "--mode", "client",
              "--connect", "${ZENOH_ENDPOINT:-tcp/zenohd:7447}",
              "--zenoh-config", "${ZENOH_CONFIG:-/etc/telesdm/zenoh/client.json5}"]
    environment:
      <<: *telesdm-env
      TELESDM_HEALTH_ROLE: server

  intent:
    <<: *telesdm
    command: ["intent", "--robot", "${TELESDM_ROBOT:-pa10}", "--mode", "client",
              "--connect", "${ZENOH_ENDPOINT:-tcp/zenohd:7447}",
              "--zenoh-config", "${ZENOH_CONFIG:-/etc/telesdm/zenoh/client.json5}"]
    environment:
      <<: *telesdm-env
      TELESDM_HEALTH_ROLE: intent

  viewer:
    <<: *telesdm
    command: ["client", "--device", "browser", "--host", "0.0.0.0", "--port", "8080",
              "--robot", "${TELESDM_ROBOT:-pa10}", "--mode", "client",
              "--connect", "${ZENOH_ENDPOINT:-tcp/zenohd:7447}",
              "--zenoh-config", "${ZENOH_CONFIG:-/etc/telesdm/zenoh/client.json5}"]
    environment:
      <<: *telesdm-env
      TELESDM_HEALTH_ROLE: client
      TELESDM_HEALTH_ID: viewer-*
    ports:
      # The viewer has no login of its own and drives the arm: publish it on the host's
      # loopback only, and put an authenticating reverse proxy in front for remote operators.
      - "127.0.0.1:${VIEWER_PORT:-8080}:8080"

volumes:
  telesdm-cache:
