# weldcorr cell service image (also runs the fake controller in docker-compose.yml).
FROM python:3.11-slim-bookworm

# Open3D needs libusb-1.0, libgomp, libEGL and libGL (with libX11) at import time.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libegl1 libgl1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY kvp_client ./kvp_client
COPY fake_controller ./fake_controller
COPY cad ./cad
COPY weldcorr ./weldcorr
RUN pip install --no-cache-dir .

RUN useradd --create-home --uid 1000 weldcorr && mkdir -p /data && chown weldcorr /data
USER weldcorr
ENV WELDCORR_DATA_DIR=/data
VOLUME ["/data"]
EXPOSE 8000
CMD ["weldcorr", "serve", "--config", "/etc/weldcorr/cell.toml", "--host", "0.0.0.0", "--port", "8000"]
