# The cell service and a fake KUKAVARPROXY controller. The configuration is mounted from the host
# (./examples/cell.toml by default; set WELDCORR_CELL_CONFIG to use another file).
# On a real cell drop the fake-controller service and point WELDCORR_CONTROLLER__HOST at the KRC.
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
