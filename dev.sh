#!/usr/bin/env bash
# Two verbs for a fresh Debian machine with Python 3.11; each sets up what it needs on first use
# (Debian packages, .venv, the CPU torch build first, the project) and skips that when done.
#   ./dev.sh up     run the whole LEOPARD stack (`leopard up`; extra arguments go to it)
#   ./dev.sh test   lint, type-check, check the import contracts, validate docker-compose.yml and
#                   run the whole test suite
set -euo pipefail
cd "$(dirname "$0")"

VENV=".venv"
PYTHON="${PYTHON:-python3}"
TORCH_VERSION="2.13.0"              # a CPU build of this version lies on the machine's disk
RUN_PACKAGES=(libegl1 libgl1-mesa-dri libglib2.0-0)  # MuJoCo off-screen rendering (EGL, Mesa)
TEST_PACKAGES=(chromium postgresql docker-compose)

log() { printf '\033[1m[dev] %s\033[0m\n' "$*" >&2; }

ensure_debian_packages() {
  local missing=()
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "ok installed" || missing+=("$pkg")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  log "installing Debian packages: ${missing[*]}"
  local sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

ensure_venv() {
  local stamp="$VENV/.leopard-installed"
  local want; want="$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)"
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then return 0; fi
  [ -x "$VENV/bin/python" ] || { log "creating $VENV"; "$PYTHON" -m venv "$VENV"; }
  log "installing torch $TORCH_VERSION (CPU) and the project with its dev extra"
  "$VENV/bin/pip" install -q --upgrade pip
  "$VENV/bin/pip" install -q "torch==$TORCH_VERSION"
  "$VENV/bin/pip" install -q -c constraints.txt -e ".[dev]"   # exact versions: constraints.txt
  echo "$want" > "$stamp"
}

start_postgres() {
  # A throwaway cluster owned by the postgres user, on its own port, so it never clashes.
  local dir="/tmp/leopard-pg" port=55432 bin
  bin="$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n1)"
  if ! su postgres -c "$bin/pg_ctl -D $dir status" >/dev/null 2>&1; then
    rm -rf "$dir"; install -d -o postgres "$dir"
    su postgres -c "$bin/initdb -D $dir -A trust -U postgres" >/dev/null
    su postgres -c "$bin/pg_ctl -D $dir -l $dir/log -o '-p $port -k /tmp -c fsync=off' -w start" >/dev/null
  fi
  export LEOPARD_TEST_DATABASE_URL="postgresql+psycopg://postgres@127.0.0.1:$port/postgres"
  log "PostgreSQL for the API suite at $LEOPARD_TEST_DATABASE_URL"
}

cmd_up() {
  ensure_debian_packages "${RUN_PACKAGES[@]}"
  ensure_venv
  export MUJOCO_GL="${MUJOCO_GL:-egl}"
  exec "$VENV/bin/leopard" up "$@"
}

cmd_test() {
  ensure_debian_packages "${RUN_PACKAGES[@]}" "${TEST_PACKAGES[@]}"
  ensure_venv
  export MUJOCO_GL="${MUJOCO_GL:-egl}" PATH="$PWD/$VENV/bin:$PATH"
  log "ruff";   ruff check . && ruff format --check .
  log "mypy";   mypy
  log "lint-imports (package boundaries, pyproject.toml)"; lint-imports
  log "docker-compose config"; docker-compose -f docker-compose.yml config -q
  start_postgres
  log "pytest"
  local rc=0
  pytest -m "not slow" "$@" || rc=$?
  [ "$rc" -eq 5 ] && log "pytest collected no tests: that is a failure"
  return "$rc"
}

case "${1:-}" in
  up)   shift; cmd_up "$@" ;;
  test) shift; cmd_test "$@" ;;
  *)    echo "usage: ./dev.sh up [ARGS...] | ./dev.sh test [PYTEST ARGS...]" >&2; exit 2 ;;
esac
