"""The paper's environments, registered with gymnasium under the ``leopard`` namespace.

Importing this package registers ``leopard/CliffWalking-v0``, ``leopard/LunarLander-v0``,
``leopard/HalfCheetah-v4``, ``leopard/HalfCheetah-v5`` and ``leopard/Ant-v4`` with their fixed
horizons; it imports neither torch nor stable-baselines3 (the web UI imports it to render), and
the environment modules themselves (Box2D, MuJoCo) load only when an env is made.

Render contract: every env's ``reset()`` and ``step()`` info holds
``info["render_state"]: dict[str, np.ndarray]`` for the state just reached, and ``reset()``'s
info holds ``info["render_constants"]: dict[str, np.ndarray]`` for the episode; they become the
``render_<name>`` arrays of a trajectory (`array_spec` declares them) from which
`trainer.envs.render.render_fragment` re-renders any fragment in another process.
"""

from __future__ import annotations

import os
import warnings

import gymnasium

from trainer.envs.defaults import ENV_DEFAULTS, ENV_IDS, EnvDefaults, env_defaults
from trainer.envs.spec import array_spec

# Every frame is rendered off-screen on headless machines; MuJoCo reads this when it is first
# imported, which happens only later, when a MuJoCo env is made.
os.environ.setdefault("MUJOCO_GL", "egl")
# Likewise pygame (toy-text, Box2D, classic control): without a display it probes for Wayland on
# every render and logs "XDG_RUNTIME_DIR is invalid" as an error, in the trainer, the launcher
# and the UI alike.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

_ENTRY_POINTS = {
    "leopard/CliffWalking-v0": "trainer.envs.cliff_walking:FixedHorizonCliffWalking",
    "leopard/LunarLander-v0": "trainer.envs.lunar_lander:FixedHorizonLunarLander",
    "leopard/HalfCheetah-v4": "trainer.envs.mujoco:HalfCheetahV4",
    "leopard/HalfCheetah-v5": "trainer.envs.mujoco:HalfCheetahV5",
    "leopard/Ant-v4": "trainer.envs.mujoco:AntV4",
}

for _env_id, _entry_point in _ENTRY_POINTS.items():
    gymnasium.register(
        id=_env_id,
        entry_point=_entry_point,
        max_episode_steps=ENV_DEFAULTS[_env_id].horizon,
    )

# leopard/HalfCheetah-v4 is the paper's env; gymnasium would warn on every make that the
# leopard/HalfCheetah-v5 registered beside it is newer.
warnings.filterwarnings(
    "ignore", message=r".*leopard/HalfCheetah-v4 is out of date", category=DeprecationWarning
)

__all__ = ["ENV_DEFAULTS", "ENV_IDS", "EnvDefaults", "array_spec", "env_defaults"]
