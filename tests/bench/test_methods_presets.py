"""The method registry and the presets against the paper's numbers (Section 4.1, Table 1)."""

from __future__ import annotations

import pytest

from trainer.bench.methods import (
    METHODS,
    NO_FEEDBACK,
    PREFS,
    FeedbackAmounts,
    Method,
    get_method,
    parse_methods,
)
from trainer.bench.presets import (
    bench_reward_training,
    get_preset,
    with_overrides,
)
from trainer.config import ConfigError, parse_assignments
from trainer.envs.defaults import ENV_IDS, env_defaults

CLIFF = "leopard/CliffWalking-v0"


def test_registry_holds_every_method_of_the_brief() -> None:
    expected = {
        "leopard-prefs",
        "leopard-pos",
        "leopard-prefs-pos",
        "leopard-pos-neg",
        "leopard-all",
        "rlhf",
        "ailp",
    }
    for epochs in (1, 2, 4, 8):
        expected |= {f"deepirl-e{epochs}", f"deepirl-rlhf-e{epochs}", f"ailp-e{epochs}"}
    assert expected <= set(METHODS)


def test_a_scaled_ensemble_keeps_its_members_and_queries() -> None:
    scaled = METHODS["leopard-prefs-pos-newest-scaled"]
    plain = METHODS["leopard-prefs-pos-newest"]
    assert (scaled.ensemble_size, scaled.query_selection) == (plain.ensemble_size, "newest")
    assert scaled.ensemble_size > 1
    assert plain.agent_reward_std is None and scaled.agent_reward_std is not None


@pytest.mark.parametrize("name", ["ailp-ensemble", "ailp-ensemble-scaled"])
def test_ailps_ensemble_is_leopards_ensemble_with_ailps_loss(name: str) -> None:
    leopard = METHODS[name.replace("ailp-ensemble", "leopard-prefs-pos-newest")]
    ailp = METHODS[name]
    assert (ailp.loss, leopard.loss) == ("ailp", "leopard")
    same = ("mix", "ensemble_size", "query_selection", "agent_reward_std", "epochs")
    assert [getattr(ailp, f) for f in same] == [getattr(leopard, f) for f in same]


@pytest.mark.parametrize(
    ("method", "amounts"),
    [
        # Paper, CliffWalking: mixed setting n_demos=2, n_prefs=64; positive demos only 4.
        ("leopard-prefs-pos", (64, 2, 0)),
        ("deepirl-rlhf-e4", (64, 2, 0)),
        ("ailp", (64, 2, 0)),
        ("leopard-pos", (0, 4, 0)),
        ("deepirl-e2", (0, 4, 0)),
        ("leopard-prefs", (128, 0, 0)),
        ("rlhf", (128, 0, 0)),
        ("leopard-pos-neg", (0, 2, 2)),
        ("leopard-all", (43, 1, 1)),
    ],
)
def test_cliffwalking_feedback_amounts(method: str, amounts: tuple[int, int, int]) -> None:
    budget = get_preset(CLIFF).budget
    got = get_method(method).amounts(max_prefs=budget.max_prefs, max_demos=budget.max_demos)
    assert (got.n_prefs, got.n_pos_demos, got.n_neg_demos) == amounts


@pytest.mark.parametrize(
    ("env_id", "horizon", "fragment", "steps", "mixed"),
    [
        ("leopard/HalfCheetah-v4", 1000, 32, 2_000_000, (256, 4)),
        (CLIFF, 250, 16, 256_000, (64, 2)),
        ("leopard/LunarLander-v0", 250, 32, 8_000_000, (256, 4)),
        ("leopard/Ant-v4", 1000, 32, 4_000_000, (512, 4)),
    ],
)
def test_paper_presets_follow_table_1(
    env_id: str, horizon: int, fragment: int, steps: int, mixed: tuple[int, int]
) -> None:
    preset = get_preset(env_id, "paper")
    budget = preset.budget
    assert (budget.horizon, budget.fragment_length, budget.rollout_steps) == (
        horizon,
        fragment,
        steps,
    )
    assert budget.iterations == 8 and preset.seeds == 16
    both = get_method("leopard-prefs-pos").amounts(
        max_prefs=budget.max_prefs, max_demos=budget.max_demos
    )
    assert (both.n_prefs, both.n_pos_demos) == mixed
    reduced = get_preset(env_id, "reduced")
    assert reduced.budget.rollout_steps < steps and reduced.seeds < 16


def test_methods_are_validated() -> None:
    assert [m.name for m in parse_methods("rlhf, ailp,rlhf")] == ["rlhf", "ailp"]
    with pytest.raises(ValueError, match="unknown method 'leopard'"):
        parse_methods("leopard")
    with pytest.raises(ValueError, match="at least one method"):
        parse_methods(" , ")
    assert get_method("deepirl-e4").epochs_label == "4"
    assert get_method("ailp").epochs_label == "Dynamic"


def test_budget_overrides_and_their_errors() -> None:
    budget = with_overrides(get_preset(CLIFF).budget, iterations=4, max_prefs=None)
    assert budget.iterations == 4 and budget.max_prefs == 128
    assert budget.steps_per_iteration == 256_000 // 5
    with pytest.raises(ValueError, match="less than one episode"):
        with_overrides(budget, rollout_steps=1000)
    with pytest.raises(ValueError, match="no preset 'huge'"):
        get_preset(CLIFF, "huge")


def test_every_envs_reward_training_settings_are_config_fields() -> None:
    for env_id in ENV_IDS:
        overrides = env_defaults(env_id).reward_training
        config = bench_reward_training(env_id, {}).model_dump()
        assert {key: config[key] for key in overrides} == dict(overrides)


def test_reward_training_overrides_are_typed_and_validated() -> None:
    parsed = parse_assignments(
        ["beta_demonstrations=1", "patience = 5", "split_demonstrations=false", "patience=6"],
        flag="--reward-training",
    )
    assert parsed == {"beta_demonstrations": 1, "patience": 6, "split_demonstrations": False}
    config = bench_reward_training(CLIFF, parsed)
    assert (config.beta_demonstrations, config.split_demonstrations) == (1.0, False)
    assert isinstance(config.beta_demonstrations, float)
    # Without overrides the env's own settings stand (CliffWalking: beta 0.1).
    assert bench_reward_training(CLIFF, {}).beta_demonstrations == 0.1
    with pytest.raises(ConfigError, match="--reward-training takes KEY=VALUE, got 'beta'"):
        parse_assignments(["beta"], flag="--reward-training")
    for text, message in [
        ("beta=1", r"unknown key 'beta' \(known keys: .*beta_demonstrations"),
        ("patience=many", "patience: Input should be a valid integer"),
        ("split_demonstrations=maybe", "split_demonstrations: Input should be a valid boolean"),
        ("beta_demonstrations=0", "beta_demonstrations: Input should be greater than 0"),
    ]:
        overrides = parse_assignments([text], flag="--reward-training")
        with pytest.raises(ConfigError, match=f"^--reward-training: {message}"):
            bench_reward_training(CLIFF, overrides)


def test_only_the_true_reward_reference_takes_no_feedback() -> None:
    reference = get_method("true-reward")
    assert reference.amounts(max_prefs=128, max_demos=4) == FeedbackAmounts(0, 0, 0)
    assert reference.epochs_label == "no reward model"
    with pytest.raises(ValueError, match="needs at least one feedback type"):
        Method("leopard-nothing", "leopard", NO_FEEDBACK, None, "Nothing")
    with pytest.raises(ValueError, match="RL on the true reward takes none"):
        Method("true-reward-prefs", "true-reward", PREFS, None, "Cheating")


def test_the_cpu_preset_scales_the_mujoco_sweep_and_its_demonstrators() -> None:
    for env_id in ("leopard/HalfCheetah-v4", "leopard/Ant-v4"):
        cpu, paper = get_preset(env_id, "cpu"), get_preset(env_id, "paper")
        assert cpu.seeds == 4 and cpu.budget.rollout_steps < paper.budget.rollout_steps
        assert cpu.budget.model_copy(update={"rollout_steps": 0}) == paper.budget.model_copy(
            update={"rollout_steps": 0}
        )  # only the rollout steps differ from the paper's budget
        tables = cpu.demonstrators
        assert tables["positive"].training_steps < env_defaults(env_id).demo_positive.training_steps
        assert tables["negative"].n_selected <= tables["negative"].n_agents
