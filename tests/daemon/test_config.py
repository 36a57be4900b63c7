"""Config files (TOML, YAML) and flags map onto DaemonConfig; mistakes name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from trainer.daemon.config import ConfigError, DaemonConfig, load_config

TOML = """
iterations = 3
rollout_steps = 4000
queries_per_iteration = 5

[wait]
mode = "schedule"
interval_seconds = 7.5

[retry]
maximum = 4.0

[reward_training]
learning_rate = 0.001

[reward_model]
hidden_sizes = [8, 8]
"""

YAML = """
iterations: 3
rollout_steps: 4000
queries_per_iteration: 5
wait: {mode: schedule, interval_seconds: 7.5}
retry: {maximum: 4.0}
reward_training: {learning_rate: 0.001}
reward_model: {hidden_sizes: [8, 8]}
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("name", "text"), [("c.toml", TOML), ("c.yaml", YAML), ("c.yml", YAML)])
def test_toml_and_yaml_give_the_same_config(tmp_path: Path, name: str, text: str) -> None:
    config = load_config(write(tmp_path, name, text))
    assert config.iterations == 3
    assert config.steps_per_iteration == 1000  # floor(4000 / (3 + 1))
    assert config.wait.mode == "schedule"
    assert config.wait.interval_seconds == 7.5
    assert config.wait.min_answers == 16  # untouched default
    assert config.retry.maximum == 4.0
    assert config.reward_training.learning_rate == 0.001
    assert config.reward_model.hidden_sizes == (8, 8)
    loop = config.loop_config("leopard/CliffWalking-v0")
    assert (loop.n_iterations, loop.steps_per_phase, loop.preferences_per_iteration) == (3, 1000, 5)
    assert loop.reward_training.learning_rate == 0.001


def test_precedence_defaults_then_file_then_flags(tmp_path: Path) -> None:
    path = write(tmp_path, "c.toml", "iterations = 3\nseed = 5\n")
    config = load_config(
        path,
        defaults={"iterations": 8, "fragment_length": 32, "seed": 1},
        overrides={"seed": 9, "min_answers": 2, "wait_mode": "answers", "rollout_steps": None},
    )
    assert (config.iterations, config.fragment_length, config.seed) == (3, 32, 9)
    assert (config.wait.mode, config.wait.min_answers) == ("answers", 2)
    assert config.rollout_steps == DaemonConfig().rollout_steps


def test_a_default_table_is_merged_key_by_key_with_the_files(tmp_path: Path) -> None:
    path = write(tmp_path, "c.toml", "[reward_training]\nlearning_rate = 0.001\n")
    defaults = {"reward_training": {"split_demonstrations": True, "beta_demonstrations": 0.1}}
    config = load_config(path, defaults=defaults).reward_training
    assert (config.learning_rate, config.split_demonstrations) == (0.001, True)
    assert config.beta_demonstrations == 0.1
    override = write(tmp_path, "d.toml", "[reward_training]\nbeta_demonstrations = 2.0\n")
    assert load_config(override, defaults=defaults).reward_training.beta_demonstrations == 2.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("iteratons = 3\n", r"unknown key\(s\) \['iteratons'\]"),
        ("[wait]\nmin_answer = 3\n", r"\[wait\]: unknown key\(s\) \['min_answer'\]"),
        ("iterations = 'eight'\n", "iterations must be an integer"),
        ("iterations = 0\n", "iterations must be >= 1"),
        ("wait = 3\n", r"\[wait\] must be a table"),
        ("[wait]\nmode = 'whenever'\n", "wait mode must be 'answers' or 'schedule'"),
        ("iterations = 8\nrollout_steps = 5\n", "rollout_steps"),
        ("iterations = [\n", "is not valid"),
        ("[reward_training]\nlr = 1\n", r"\[reward_training\]: unknown key\(s\) \['lr'\]"),
        ("[reward_model]\ninputs = ['x']\n", "inputs must be a non-empty subset"),
    ],
)
def test_bad_files_fail_with_a_message_naming_the_problem(
    tmp_path: Path, text: str, message: str
) -> None:
    path = write(tmp_path, "bad.toml", text)
    with pytest.raises(ConfigError, match=message) as caught:
        load_config(path)
    assert str(path) in str(caught.value)
    assert "\n" not in str(caught.value)


def test_missing_file_and_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match=r"use a \.toml, \.yaml or \.yml file"):
        load_config(write(tmp_path, "c.json", "{}"))
    with pytest.raises(ConfigError, match="top level must be a table"):
        load_config(write(tmp_path, "c.yaml", "- 1\n- 2\n"))
