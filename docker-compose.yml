# The same processes `leopard up` starts, one container each, sharing one data volume.
# Tokens come from the environment (create them once with `leopard token create`).
x-leopard: &leopard
  build: .
  image: leopard:latest
  volumes:
    - leopard-data:/data
  environment: &leopard-env
    LEOPARD_DATA_DIR: /data
    LEOPARD_ENV: ${LEOPARD_ENV:-leopard/CliffWalking-v0}
    MUJOCO_GL: egl

services:
  server:
    <<: *leopard
    command: ["server", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"]
      interval: 10s
      timeout: 5s
      retries: 5

  trainer:
    <<: *leopard
    command: ["trainer", "--server", "http://server:8000", "--env", "${LEOPARD_ENV:-leopard/CliffWalking-v0}"]
    environment:
      <<: *leopard-env
      LEOPARD_TOKEN: ${LEOPARD_TRAINER_TOKEN:-}
    depends_on:
      server:
        condition: service_healthy

  webui:
    <<: *leopard
    command: ["ui", "--server", "http://server:8000", "--host", "0.0.0.0", "--port", "8080"]
    environment:
      <<: *leopard-env
      LEOPARD_TOKEN: ${LEOPARD_LABELLER_TOKEN:-}
    ports:
      - "8080:8080"
    depends_on:
      server:
        condition: service_healthy

  oracle:
    <<: *leopard
    profiles: ["oracle"]
    command: ["oracle", "--server", "http://server:8000", "--env", "${LEOPARD_ENV:-leopard/CliffWalking-v0}"]
    environment:
      <<: *leopard-env
      LEOPARD_TOKEN: ${LEOPARD_ORACLE_TOKEN:-}
    depends_on:
      server:
        condition: service_healthy

volumes:
  leopard-data:
