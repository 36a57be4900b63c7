# The processes `leopard up` starts, one container each, from one image, sharing one data volume
# (database, tokens, runs, render cache). First create the tokens once:
#   docker-compose run --rm migrate                       # Alembic to head
#   docker-compose run --rm server token create --role trainer --name trainer
#   docker-compose run --rm server token create --role labeller --name me
# and put them in .env as LEOPARD_TRAINER_TOKEN, LEOPARD_LABELLER_TOKEN (and
# LEOPARD_ORACLE_TOKEN, a labeller token, for `docker-compose --profile oracle up`).
#
# Start-up order: migrate (once) -> server (healthy) -> preflight (once: the tokens are set and
# accepted) -> trainer (healthy once it registered the env) -> webui; with the oracle profile,
# oracle-preflight and demos (once: made, or taken from their cache) -> oracle, after the
# trainer is healthy.
# Failing clearly: one-shot services never restart, so a bad token or a bad setting stops the
# stack once with one line (`docker-compose logs preflight`). Long-lived services restart after
# a crash, at most 5 times (docker restarts any non-zero exit, exit 2 included: the preflight
# catches the operator's mistakes before them).
x-leopard: &leopard
  build: .
  image: leopard:latest
  volumes:
    - leopard-data:/data
  environment: &leopard-env
    LEOPARD_DATA_DIR: /data
    MUJOCO_GL: egl

x-restart: &restart-after-crash
  restart: "on-failure:5"

services:
  migrate:
    <<: *leopard
    command: ["db", "upgrade"]
    restart: "no"

  server:
    <<: [*leopard, *restart-after-crash]
    command: ["server", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"]
      interval: 5s
      timeout: 5s
      retries: 12

  preflight:
    <<: *leopard
    entrypoint: ["python", "-m", "leopard.preflight"]
    command:
      - "tokens"
      - "--server"
      - "http://server:8000"
      - "trainer:LEOPARD_TRAINER_TOKEN"
      - "labeller:LEOPARD_LABELLER_TOKEN"
    environment:
      <<: *leopard-env
      LEOPARD_TRAINER_TOKEN: ${LEOPARD_TRAINER_TOKEN:-}
      LEOPARD_LABELLER_TOKEN: ${LEOPARD_LABELLER_TOKEN:-}
    restart: "no"
    depends_on:
      server:
        condition: service_healthy

  trainer:
    <<: [*leopard, *restart-after-crash]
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
      LEOPARD_ENV: ${LEOPARD_ENV:-leopard/CliffWalking-v0}
    # Healthy once it has registered its env: the oracle needs it.
    healthcheck:
      test: ["CMD-SHELL", "python -m leopard.preflight env-registered --server http://server:8000 --env \"$$LEOPARD_ENV\""]
      interval: 5s
      timeout: 10s
      retries: 60
    depends_on:
      server:
        condition: service_healthy
      preflight:
        condition: service_completed_successfully

  webui:
    <<: [*leopard, *restart-after-crash]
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
    depends_on:
      server:
        condition: service_healthy
      preflight:
        condition: service_completed_successfully

  # Positive demonstrations for the oracle to upload and rank; cached in the demos volume, so
  # only the first `up` trains the demonstrators.
  demos:
    <<: *leopard
    profiles: ["oracle"]
    command:
      - "demos"
      - "make"
      - "--env"
      - "${LEOPARD_ENV:-leopard/CliffWalking-v0}"
      - "--polarity"
      - "positive"
      - "--n"
      - "${LEOPARD_ORACLE_DEMOS:-6}"
      - "--out"
      - "/demos"
    volumes:
      - leopard-demos:/demos
    restart: "no"

  oracle-preflight:
    <<: *leopard
    profiles: ["oracle"]
    entrypoint: ["python", "-m", "leopard.preflight"]
    command: ["tokens", "--server", "http://server:8000", "labeller:LEOPARD_ORACLE_TOKEN"]
    environment:
      <<: *leopard-env
      LEOPARD_ORACLE_TOKEN: ${LEOPARD_ORACLE_TOKEN:-}
    restart: "no"
    depends_on:
      server:
        condition: service_healthy

  oracle:
    <<: [*leopard, *restart-after-crash]
    profiles: ["oracle"]
    command:
      - "oracle"
      - "--server"
      - "http://server:8000"
      - "--env"
      - "${LEOPARD_ENV:-leopard/CliffWalking-v0}"
      - "--token"
      - "${LEOPARD_ORACLE_TOKEN:-}"
      - "--demos"
      - "/demos"
    volumes:
      - leopard-data:/data
      - leopard-demos:/demos:ro
    depends_on:
      oracle-preflight:
        condition: service_completed_successfully
      demos:
        condition: service_completed_successfully
      trainer:
        condition: service_healthy

volumes:
  leopard-data:
  leopard-demos:
