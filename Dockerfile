# One image for every LEOPARD process; docker-compose.yml picks the command.
FROM python:3.11-slim

RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/*

# Point this at a CPU-only wheel index to keep the image small (a plain torch pulls CUDA).
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} \
    PIP_NO_CACHE_DIR=1 \
    MUJOCO_GL=egl \
    LEOPARD_DATA_DIR=/data

WORKDIR /app
RUN pip install "torch==2.13.0"
COPY pyproject.toml README.md constraints.txt ./
COPY leopard ./leopard
COPY server ./server
COPY trainer ./trainer
COPY webui ./webui
COPY oracle ./oracle
COPY migrations ./migrations
RUN pip install -c constraints.txt .

VOLUME ["/data"]
ENTRYPOINT ["leopard"]
CMD ["--help"]
