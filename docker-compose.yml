# The processes `leopard up` starts, one container each, from one image, sharing one data volume
# (database, tokens, runs, render cache). First create the tokens once:
#   docker-compose run --rm migrate                       # Alembic to head
#   docker-compose run --rm server token create --role trainer --name trainer
#   docker-compose run --rm server token create --role labeller --name me
# and put them in .env as LEOPARD_TRAINER_TOKEN, LEOPARD_LABELLER_TOKEN (and
# LEOPARD_ORACLE_TOKEN, a labeller token, for `docker-compose --profile oracle up`).
x-leopard: &leopard
  build: .
  image: leopard:latest
  volumes:
    - leopard-data:/data
  environment: &leopard-env
    LEOPARD_DATA_DIR: /data
    MUJOCO_GL: egl

services:
  migrate:
    <<: *leopard
    command: ["db", "upgrade"]

  server:
    <<: *leopard
    command: ["server", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"]
      interval: 10s
      timeout: 5s
      retries: 5

  trainer:
    <<: *leopard
    command:
      - "trainer"
      - "--server"
      - "http://server:8000"
      - "--env"
      - "${LEOPARD_ENV:-leopard/CliffWalking-v0}"
      - "--data-dir"
      - "/data"
      - "--no-progress"
    environment:
      <<: *leopard-env
      LEOPARD_TOKEN: ${LEOPARD_TRAINER_TOKEN:-}
    restart: on-failure
    depends_on:
      server:
        condition: service_healthy

  webui:
    <<: *leopard
    command:
      - "ui"
      - "--server"
      - "http://server:8000"
      - "--host"
      - "0.0.0.0"
      - "--port"
      - "8080"
      - "--cache-dir"
      - "/data/render-cache"
    environment:
      <<: *leopard-env
      LEOPARD_TOKEN: ${LEOPARD_LABELLER_TOKEN:-}
    ports:
      - "8080:8080"
    restart: on-failure
    depends_on:
      server:
        condition: service_healthy

  oracle:
    <<: *leopard
    profiles: ["oracle"]
    command:
      - "oracle"
      - "--server"
      - "http://server:8000"
      - "--env"
      - "${LEOPARD_ENV:-leopard/CliffWalking-v0}"
      - "--token"
      - "${LEOPARD_ORACLE_TOKEN:-}"
    restart: on-failure
    depends_on:
      server:
        condition: service_healthy

volumes:
  leopard-data:
