"""The compose stack's one-shot checks (`leopard.preflight`) against a real server, and the
compose file's start-up order and restart policies."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.support.server_process import ServerProcess
from tests.webui.support import register_env

ROOT = Path(__file__).resolve().parents[1]
ENV = "leopard/CliffWalking-v0"


def preflight(*args: str, **variables: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "leopard.preflight", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, **variables},
    )


@pytest.mark.e2e
def test_tokens_are_checked_once_with_one_line(server: ServerProcess) -> None:
    trainer, labeller = server.tokens["trainer"], server.tokens["labeller"]
    need = ("tokens", "--server", server.url, "trainer:T", "labeller:L")
    assert preflight(*need, T=trainer, L=labeller).returncode == 0
    for variables, expected in [
        ({"T": "", "L": labeller}, "T is empty"),
        ({"T": labeller, "L": labeller}, "with role labeller, not trainer"),
        ({"T": trainer, "L": "not-a-token"}, "the server refused L"),
    ]:
        result = preflight(*need, **variables)
        assert result.returncode == 2
        assert result.stderr.splitlines() == [result.stderr.strip()]
        assert expected in result.stderr


@pytest.mark.e2e
def test_the_trainer_is_healthy_once_its_env_is_registered(server: ServerProcess) -> None:
    check = ("env-registered", "--server", server.url, "--env", ENV)
    token = server.tokens["trainer"]
    assert preflight(*check, LEOPARD_TOKEN=token).returncode == 1
    register_env(server.client("admin"), ENV)
    assert preflight(*check, LEOPARD_TOKEN=token).returncode == 0


def test_compose_starts_in_order_and_never_loops_on_bad_input() -> None:
    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    one_shot = {"migrate", "preflight", "oracle-preflight", "demos"}
    for name, service in services.items():
        policy = service.get("restart")
        if name in one_shot:
            assert policy == "no", name
        else:
            assert policy.startswith("on-failure:"), name  # bounded, never "always"

    def needs(name: str) -> dict[str, str]:
        return {dep: how["condition"] for dep, how in services[name]["depends_on"].items()}

    assert needs("server") == {"migrate": "service_completed_successfully"}
    assert needs("trainer")["preflight"] == "service_completed_successfully"
    assert needs("oracle") == {
        "oracle-preflight": "service_completed_successfully",
        "demos": "service_completed_successfully",
        "trainer": "service_healthy",
    }
    assert "healthcheck" in services["trainer"]
    assert "/demos" in services["oracle"]["command"]
    assert any(volume.startswith("leopard-demos:") for volume in services["oracle"]["volumes"])
