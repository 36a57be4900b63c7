"""One name per setting: a flag, a config-file key and a job-file field of one setting agree.

Each round trip sets a setting one way (flag, TOML key, bench flag) and reads it back another,
so a renamed flag, key or field breaks it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from leopard.cli import build_parser
from leopard.up import trainer_args
from trainer.bench.cli import BUDGET_FLAGS
from trainer.bench.job import loop_config
from trainer.bench.methods import get_method
from trainer.bench.presets import bench_reward_training, get_preset
from trainer.bench.runner import Job
from trainer.config import ConfigError, LoopConfig
from trainer.daemon.cli import SETTING_FLAGS
from trainer.daemon.config import WAIT_PREFIX, TrainerConfig, load_trainer_config
from trainer.envs.defaults import ENV_DEFAULTS

CLIFF = "leopard/CliffWalking-v0"
# A value for every setting flag, unlike its default.
SAMPLES: dict[str, Any] = {
    "seed": 3,
    "iterations": 3,
    "rollout_steps": 4000,
    "queries_per_iteration": 5,
    "fragment_length": 8,
    "newest_fraction": 0.25,
    "query_selection": "entropy",
    "rare_fraction": 0.5,
    "candidate_factor": 3,
    "n_envs": 2,
    "early_end": "absorb",
    "agent_reward_std": 0.5,
    "exploration_bonus": 0.5,
    "exploration_decay": 0.25,
    "first_phase": "novelty",
    "device": "cpu:0",
    "wait_mode": "schedule",
    "wait_min_answers": 4,
    "wait_interval_seconds": 7.5,
    "wait_poll_seconds": 0.5,
    "wait_server_seconds": 2.5,
}
# What a setting needs beside it to be valid (a table, so after the top-level keys).
NEEDS: dict[str, str] = {"exploration_bonus": "[reward_model]\nensemble_size = 3\n"}


def parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def toml_line(name: str, value: Any) -> str:
    literal = f'"{value}"' if isinstance(value, str) else repr(value)
    if name.startswith(WAIT_PREFIX):
        return f"[wait]\n{name.removeprefix(WAIT_PREFIX)} = {literal}\n"
    return f"{name} = {literal}\n"


def test_every_setting_has_a_sample() -> None:
    assert set(SAMPLES) == set(SETTING_FLAGS)


@pytest.mark.parametrize("name", SETTING_FLAGS)
def test_a_trainer_flag_and_the_config_key_of_its_name_set_the_same_thing(
    tmp_path: Path, name: str
) -> None:
    value, needs = SAMPLES[name], NEEDS.get(name, "")
    args = parse("trainer", "--server", "http://x", "--env", CLIFF, flag(name), str(value))
    base = tmp_path / "base.toml"
    base.write_text(needs)
    flags = {k: getattr(args, k) for k in SETTING_FLAGS}
    from_flag = load_trainer_config(base if needs else None, flags=flags)
    path = tmp_path / "c.toml"
    path.write_text(toml_line(name, value) + needs)
    from_file = load_trainer_config(path)
    assert from_flag == from_file
    assert from_flag != (load_trainer_config(base) if needs else TrainerConfig())


def test_leopard_up_hands_the_trainer_its_setting_flags_unchanged() -> None:
    argv = [part for name, value in SAMPLES.items() for part in (flag(name), str(value))]
    up = parse("up", *argv)
    trainer = parse("trainer", "--server", "http://x", "--env", CLIFF, *trainer_args(up))
    assert {name: getattr(trainer, name) for name in SETTING_FLAGS} == SAMPLES


def test_a_bench_budget_flag_is_the_job_file_field_and_the_loop_setting_of_its_name() -> None:
    budget = get_preset(CLIFF, "smoke").budget
    for name in BUDGET_FLAGS:
        value = getattr(budget, name) + 1
        args = parse("bench", "--env", CLIFF, "--out", "x", flag(name), str(value))
        assert getattr(args, name) == value
        changed = budget.model_copy(update={name: value})
        job = Job(CLIFF, "leopard-prefs", 0, changed)
        assert job.describe()["budget"][name] == value
        if name in LoopConfig.model_fields:
            method = get_method(job.method)
            amounts = method.amounts(max_prefs=changed.max_prefs, max_demos=changed.max_demos)
            config = loop_config(job, amounts, bench_reward_training(CLIFF, {}))
            assert getattr(config, name) == value


def test_the_envs_defaults_use_the_trainers_names() -> None:
    shared = {"iterations", "rollout_steps", "fragment_length", "reward_training", "agent"}
    for defaults in ENV_DEFAULTS.values():
        assert shared <= set(type(defaults).model_fields)
        assert shared <= set(TrainerConfig.model_fields)
        values = {name: getattr(defaults, name) for name in shared}
        config = load_trainer_config(None, defaults=values | {"agent": dict(defaults.agent)})
        assert config.rollout_steps == defaults.rollout_steps


def test_a_mistyped_key_anywhere_is_one_line_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[reward_model]\nhidden_size = [8]\n")
    with pytest.raises(ConfigError) as caught:
        load_trainer_config(path)
    assert "unknown key 'reward_model.hidden_size'" in str(caught.value)
    assert "hidden_sizes" in str(caught.value) and "\n" not in str(caught.value)


def test_the_bench_device_reaches_every_jobs_loop(tmp_path: Path) -> None:
    from trainer.bench.cli import sweep_jobs

    args = parse(
        "bench", "--env", CLIFF, "--preset", "smoke", "--out", str(tmp_path), "--device", "cuda"
    )
    (job, *_) = sweep_jobs(args, tmp_path)
    assert job.describe()["device"] == "cuda"
    amounts = get_method(job.method).amounts(max_prefs=8, max_demos=2)
    assert loop_config(job, amounts, bench_reward_training(CLIFF, {})).device == "cuda"
