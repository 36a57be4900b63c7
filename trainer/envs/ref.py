"""How to make one environment in any process: a gymnasium id, its kwargs, and for envs beyond
the paper's five, where the env comes from, its fixed horizon and how its clips are drawn.

A run, a benchmark job, a demonstration cache and the oracle all name their env by an `EnvRef`,
so two envs that differ only in their kwargs (CliffWalking with an absorbing or a leavable goal)
are never mixed up, and another process can make exactly the same env from its JSON form or
from the server's registration (`EnvRef.from_registration`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium


def import_env_module(module: str) -> Any:
    """Import ``module``, also from the current directory (where a person's own env file
    lies; the ``leopard`` script, unlike ``python -m``, does not search it)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as error:
        here = os.getcwd()
        if error.name != module.split(".")[0] or here in sys.path:
            raise
        sys.path.append(here)
        return importlib.import_module(module)


RenderPath = Literal["render_state", "mujoco_state", "replay", "frames"]
RENDER_PATHS: tuple[RenderPath, ...] = ("render_state", "mujoco_state", "replay", "frames")


@dataclass(frozen=True)
class EnvRef:
    """A gymnasium env and how to make it.

    Attributes:
        id: a gymnasium id (``leopard/...`` after ``import trainer.envs``, ``CartPole-v1``, or
            the id an ``entry_point`` is registered under).
        kwargs: keyword arguments for ``gymnasium.make``; JSON values only.
        entry_point: ``package.module:ClassName`` registered under ``id`` when ``id`` is not
            registered yet.
        package: a module imported before making the env (a third-party env package).
        horizon: the fixed episode length of an env beyond the paper's five; with it, `make`
            builds the fixed-horizon stack of `trainer.envs.generic` (None: plain
            ``gymnasium.make``, as for the paper's envs, whose registration fixes the horizon).
        render_path: how that stack records what re-renders its clips (`RENDER_PATHS`).
    """

    id: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    entry_point: str | None = None
    package: str | None = None
    horizon: int | None = None
    render_path: RenderPath | None = None

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("an env needs a gymnasium id")
        try:
            json.dumps(dict(self.kwargs))
        except TypeError as error:
            raise ValueError(f"env kwargs must be JSON values: {error}") from None
        object.__setattr__(self, "kwargs", dict(self.kwargs))
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.render_path is not None and self.render_path not in RENDER_PATHS:
            raise ValueError(f"render_path must be one of {list(RENDER_PATHS)}")
        if (self.horizon is None) != (self.render_path is None):
            raise ValueError("horizon and render_path are given together (envs beyond the paper)")

    def __hash__(self) -> int:
        return hash(self.key)

    @property
    def is_generic(self) -> bool:
        """Whether `make` builds the fixed-horizon stack of `trainer.envs.generic`."""
        return self.horizon is not None

    def load(self) -> None:
        """Import ``package`` and register ``entry_point``, so ``gymnasium.make(id)`` works."""
        if self.package:
            import_env_module(self.package)
        if self.entry_point and self.id not in gymnasium.registry:
            module, name = self.entry_point.split(":", 1)
            creator = getattr(import_env_module(module), name)
            gymnasium.register(id=self.id, entry_point=creator)

    def make(self, **extra: Any) -> gymnasium.Env[Any, Any]:
        """A new instance; ``extra`` (e.g. ``render_mode``) goes with the kwargs."""
        self.load()
        if self.is_generic:
            from trainer.envs.generic import make_fixed_horizon

            return make_fixed_horizon(self, **extra)
        return gymnasium.make(self.id, **{**self.kwargs, **extra})

    @property
    def key(self) -> str:
        """A name for file and run names: the id's last part, plus a digest of any kwargs."""
        name = self.id.rsplit("/", 1)[-1].replace(":", "-")
        if not self.kwargs:
            return name
        text = json.dumps(dict(self.kwargs), sort_keys=True)
        return f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"

    def to_dict(self) -> dict[str, Any]:
        """JSON form (`from_dict` reads it back); fields left unset are left out."""
        data: dict[str, Any] = {"id": self.id, "kwargs": dict(self.kwargs)}
        extra = {
            "entry_point": self.entry_point,
            "package": self.package,
            "horizon": self.horizon,
            "render_path": self.render_path,
        }
        return data | {name: value for name, value in extra.items() if value is not None}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnvRef:
        return cls(
            id=str(data["id"]),
            kwargs=dict(data.get("kwargs") or {}),
            entry_point=data.get("entry_point"),
            package=data.get("package"),
            horizon=data.get("horizon"),
            render_path=data.get("render_path"),
        )

    @classmethod
    def from_registration(
        cls,
        *,
        gym_id: str,
        kwargs: Mapping[str, Any],
        entry_point: str | None,
        env_package: str | None,
        horizon: int,
        render_path: str,
    ) -> EnvRef:
        """The env a server registration describes (`server.schemas.EnvPublic`'s fields).

        The paper's envs keep their plain form, so they equal the `EnvRef` the trainer made.
        """
        from trainer.envs.defaults import ENV_DEFAULTS

        if gym_id in ENV_DEFAULTS:
            return cls(gym_id, kwargs)
        if render_path not in RENDER_PATHS:
            raise ValueError(f"unknown render path {render_path!r}")
        return cls(
            gym_id,
            kwargs,
            entry_point=entry_point,
            package=env_package,
            horizon=horizon,
            render_path=render_path,
        )


def env_of(public: Any) -> EnvRef:
    """The `EnvRef` of a server registration (an ``EnvPublic``)."""
    return EnvRef.from_registration(
        gym_id=public.gym_id,
        kwargs=public.kwargs,
        entry_point=public.entry_point,
        env_package=public.env_package,
        horizon=public.horizon,
        render_path=public.render_path,
    )
