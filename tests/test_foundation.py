"""The project skeleton: the README's commands, CI, the CLI and packaging stay consistent."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def quick_start_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```(?:sh|bash|shell)\n(.*?)```", section, flags=re.S)
    return [block.strip() for block in blocks]


def run_leopard(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "leopard.cli", *args], capture_output=True, text=True, check=False
    )


def test_quick_start_has_exactly_two_one_line_commands() -> None:
    commands = quick_start_commands()
    assert len(commands) == 2
    assert all("\n" not in command for command in commands)


def test_ci_runs_exactly_the_readme_test_command() -> None:
    ci_lines = [
        line.strip()
        for line in (ROOT / ".ci/run").read_text().splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    assert ci_lines[-1] == quick_start_commands()[1]


def test_version_matches_the_distribution() -> None:
    from importlib.metadata import version

    result = run_leopard("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"leopard {version('leopard')}"


def test_help_lists_exactly_the_registered_subcommands() -> None:
    from leopard.cli import build_parser

    parser = build_parser()
    registered = set()
    for action in parser._subparsers._group_actions if parser._subparsers else []:
        registered |= set(getattr(action, "choices", {}) or {})
    result = run_leopard("--help")
    assert result.returncode == 0
    listed = set(re.findall(r"^    (\w+)\s", result.stdout, flags=re.M))
    assert listed == registered
    for command in registered:
        assert run_leopard(command, "--help").returncode == 0, command


def test_torch_requirement_admits_the_cpu_build_on_disk() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    torch = next(Requirement(r) for r in project["dependencies"] if r.startswith("torch"))
    assert torch.specifier.contains("2.13.0")
    setup = (ROOT / "dev.sh").read_text()
    assert 'TORCH_VERSION="2.13.0"' in setup


def test_markers_are_registered() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    markers = {m.split(":")[0] for m in config["tool"]["pytest"]["ini_options"]["markers"]}
    assert {"browser", "e2e", "slow"} <= markers
