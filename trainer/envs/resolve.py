"""From what a person types (``--env``, ``--env-package``, ``--env-kwargs``, ``--horizon``) to
an `EnvRef`, with every check that can fail made first, each failing with one line.

``--env`` takes one of the paper's ``leopard/...`` ids, any registered gymnasium id (after
importing ``--env-package``), gymnasium's ``module:EnvId`` form, or a ``package.module:ClassName``
entry point (registered under the id ``package-module/ClassName``). The env is made once to
check its kwargs, spaces and ``rgb_array`` rendering, and to choose how its clips are drawn.
"""

from __future__ import annotations

import difflib
import json
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.envs.defaults import ENV_DEFAULTS
from trainer.envs.generic import FixedHorizon, needs_flattening
from trainer.envs.ref import EnvRef, RenderPath, import_env_module

# Steps of the determinism check (two fresh instances, the same seed and actions).
REPLAY_CHECK_STEPS = 64
SUPPORTED_SPACES = (
    "Box, Discrete, MultiDiscrete, MultiBinary (observations also Dict/Tuple of those)"
)


class EnvError(ValueError):
    """The env cannot be used; the message is one line saying why."""


def parse_kwargs(text: str | None) -> dict[str, Any]:
    """``--env-kwargs``: a JSON object."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise EnvError(f"--env-kwargs is not valid JSON: {error}") from None
    if not isinstance(value, dict):
        raise EnvError(f"--env-kwargs must be a JSON object, got {text!r}")
    return value


def _import(module: str, what: str) -> Any:
    try:
        return import_env_module(module)
    except Exception as error:  # an env package may fail in any way while importing
        raise EnvError(f"{what}: cannot import {module!r}: {error}") from None


def _unknown_id(env_id: str) -> EnvError:
    close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return EnvError(
        f"unknown env {env_id!r}{hint}: not a registered gymnasium id; pass --env-package PKG "
        "for a third-party package, or --env package.module:ClassName"
    )


def locate(spec: str, package: str | None) -> tuple[str, str | None, str | None]:
    """Where ``--env spec`` comes from: ``(gym id, entry point, package)``.

    Raises:
        EnvError: a module that fails to import, an unknown id, an unknown class.
    """
    if package:
        _import(package, "--env-package")
    if ":" not in spec:
        if spec not in gym.registry:
            raise _unknown_id(spec)
        return spec, None, package
    module, name = spec.split(":", 1)
    if package and package != module:
        raise EnvError(f"--env {spec} names the module {module!r}; leave out --env-package")
    imported = _import(module, f"--env {spec}")
    if name in gym.registry:
        return name, None, module  # gymnasium's "module:EnvId" form
    target = getattr(imported, name, None)
    if not callable(target):
        raise EnvError(
            f"--env {spec}: module {module!r} registers no env {name!r} and has no class {name!r}"
        )
    # gymnasium ids allow no dots in a namespace
    return f"{module.replace('.', '-')}/{name}", spec, None


def space_problem(space: gym.Space[Any], *, observation: bool) -> str | None:
    """Why ``space`` is unsupported, or None."""
    if isinstance(space, spaces.Discrete):
        return None if int(space.start) == 0 else f"Discrete starting at {space.start}"
    if isinstance(space, spaces.MultiDiscrete):
        starts = np.asarray(getattr(space, "start", 0))
        return None if not np.any(starts) else "MultiDiscrete with a non-zero start"
    if isinstance(space, spaces.MultiBinary):
        return None
    if isinstance(space, spaces.Box):
        return None
    if observation and isinstance(space, spaces.Dict | spaces.Tuple):
        parts = space.spaces.values() if isinstance(space, spaces.Dict) else space.spaces
        problems = [space_problem(part, observation=True) for part in parts]
        return next((p for p in problems if p), None)
    return type(space).__name__


def check_spaces(env_id: str, env: gym.Env[Any, Any]) -> None:
    for what, space in (("observation", env.observation_space), ("action", env.action_space)):
        problem = space_problem(space, observation=what == "observation")
        if problem:
            raise EnvError(
                f"{env_id}: unsupported {what} space {space} ({problem}); "
                f"supported: {SUPPORTED_SPACES}"
            )
    action = env.action_space
    if isinstance(action, spaces.Box) and not (
        np.all(np.isfinite(action.low)) and np.all(np.isfinite(action.high))
    ):
        raise EnvError(f"{env_id}: unsupported action space {action} (a Box without finite bounds)")


def _make(env: EnvRef, **extra: Any) -> gym.Env[Any, Any]:
    """``gymnasium.make`` with the env's kwargs; a failure is one line naming the env."""
    try:
        return gym.make(env.id, **{**env.kwargs, **extra})
    except TypeError as error:
        kwargs = json.dumps(dict(env.kwargs))
        raise EnvError(f"{env.id} rejected --env-kwargs {kwargs}: {error}") from None
    except Exception as error:  # missing dependencies, bad values: whatever the env raises
        raise EnvError(f"{env.id} could not be made: {type(error).__name__}: {error}") from None


def _run_with_seed(env: EnvRef, horizon: int, *, render: bool, steps: int) -> list[np.ndarray]:
    inner = _make(
        env, max_episode_steps=horizon, **({"render_mode": "rgb_array"} if render else {})
    )
    if needs_flattening(inner.observation_space):
        inner = gym.wrappers.FlattenObservation(inner)
    wrapped = FixedHorizon(inner, horizon)
    try:
        observation, _ = wrapped.reset(seed=12345)
        wrapped.action_space.seed(6789)
        seen = [np.asarray(observation, dtype=np.float64).copy()]
        for _ in range(min(steps, horizon)):
            observation, reward, _, _, _ = wrapped.step(wrapped.action_space.sample())
            if render:
                wrapped.render()
            seen += [np.asarray(observation, dtype=np.float64).copy(), np.asarray(float(reward))]
        return seen
    finally:
        wrapped.close()


def replays_exactly(env: EnvRef, horizon: int, *, steps: int = REPLAY_CHECK_STEPS) -> bool:
    """Whether two fresh instances (the second rendering, as the UI's replay does) reset with
    the same seed and fed the same actions see the same observations and rewards."""
    first = _run_with_seed(env, horizon, render=False, steps=steps)
    second = _run_with_seed(env, horizon, render=True, steps=steps)
    return len(first) == len(second) and all(
        a.shape == b.shape and np.array_equal(a, b) for a, b in zip(first, second, strict=True)
    )


def choose_render_path(env: EnvRef, probe: gym.Env[Any, Any], horizon: int) -> RenderPath:
    """The cheapest way to reproduce the env's frames later (see `trainer.envs.generic`):
    MuJoCo state, else replay when the env replays exactly, else captured frames."""
    try:
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
    except ImportError:  # gymnasium without MuJoCo: no env can be a MuJoCo env
        MujocoEnv = ()  # type: ignore[assignment,misc]
    if isinstance(probe.unwrapped, MujocoEnv):
        return "mujoco_state"
    return "replay" if replays_exactly(env, horizon) else "frames"


def resolve_env(
    spec: str,
    *,
    package: str | None = None,
    kwargs: Mapping[str, Any] | None = None,
    horizon: int | None = None,
) -> EnvRef:
    """The `EnvRef` for ``--env spec``, checked.

    Args:
        spec: a leopard id, a gymnasium id, ``module:EnvId`` or ``package.module:ClassName``.
        package: ``--env-package``, imported first.
        kwargs: ``--env-kwargs``.
        horizon: ``--horizon``; required when the env has no ``max_episode_steps``.

    Raises:
        EnvError: one line naming the problem.
    """
    kwargs = dict(kwargs or {})
    if spec in ENV_DEFAULTS:
        if horizon is not None and horizon != ENV_DEFAULTS[spec].horizon:
            raise EnvError(f"{spec} has the paper's fixed horizon {ENV_DEFAULTS[spec].horizon}")
        plain = EnvRef(spec, kwargs)
        _make(plain).close()
        return plain
    env_id, entry_point, env_package = locate(spec, package)
    located = EnvRef(env_id, kwargs, entry_point=entry_point, package=env_package)
    located.load()
    probe = _make(located)
    try:
        check_spaces(env_id, probe)
        modes = probe.metadata.get("render_modes") or []
        if "rgb_array" not in modes:
            raise EnvError(
                f"{env_id} cannot draw clips: its render_modes {list(modes)} lack 'rgb_array'"
            )
        registered = probe.spec.max_episode_steps if probe.spec is not None else None
        horizon = horizon or registered
        if horizon is None:
            raise EnvError(
                f"{env_id} has no max_episode_steps; pass --horizon N "
                "(LEOPARD compares episodes of one fixed length)"
            )
        path = choose_render_path(located, probe, horizon)
    finally:
        probe.close()
    return EnvRef(
        env_id,
        kwargs,
        entry_point=entry_point,
        package=env_package,
        horizon=horizon,
        render_path=path,
    )
