# The cell service and a fake KUKAVARPROXY controller. The configuration is mounted from the host
# (./examples/cell.toml by default; set WELDCORR_CELL_CONFIG to use another file).
# On a real cell drop the fake-controller service and point WELDCORR_CONTROLLER__HOST at the KRC.
# API tokens: export WELDCORR_API__TOKENS on the host before `docker-compose up` (JSON list, e.g.
#   export WELDCORR_API__TOKENS='[{"name": "op", "token": "<secret>", "role": "operator"}]'
# with secrets from `python3 -c 'import secrets; print(secrets.token_urlsafe(24))'`); placeholder
# or short tokens are refused. Unset, the service makes one operator token in /data/api-token:
#   docker-compose exec weldcorr cat /data/api-token
version: "3.8"

services:
  fake-controller:
    build: .
    image: weldcorr:latest
    command: ["fake-controller", "--host", "0.0.0.0", "--port", "7000"]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('127.0.0.1', 7000), 2).close()"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 5s
    restart: unless-stopped

  weldcorr:
    build: .
    image: weldcorr:latest
    command: ["weldcorr", "serve", "--config", "/etc/weldcorr/cell.toml",
              "--host", "0.0.0.0", "--port", "8000"]
    depends_on:
      fake-controller:
        condition: service_healthy
    environment:
      WELDCORR_CONTROLLER__HOST: fake-controller
      WELDCORR_CONTROLLER__PORT: "7000"
      WELDCORR_DATA_DIR: /data
      WELDCORR_API__TOKENS:      # passed through from the host's environment when set
    volumes:
      - ${WELDCORR_CELL_CONFIG:-./examples/cell.toml}:/etc/weldcorr/cell.toml:ro
      - weldcorr-data:/data
    ports:
      - "127.0.0.1:8000:8000"   # loopback of the host only
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 30s
    restart: unless-stopped

volumes:
  weldcorr-data:
