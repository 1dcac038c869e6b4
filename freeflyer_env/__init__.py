"""Gymnasium environments of a free-flying robot in micro-gravity with payload grasps."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS"]

#: Environment IDs registered by ``import freeflyer_env``.
ENV_IDS: tuple[str, ...] = ("FreeFlyer-v0", "FreeFlyerDocking-v0", "FreeFlyerExcitation-v0")

if "FreeFlyer-v0" not in registry:
    register(
        id="FreeFlyer-v0",
        entry_point="freeflyer_env.envs.freeflyer:FreeFlyerEnv",
        max_episode_steps=400,  # 20 s at the default control_dt = 0.05 s
    )

if "FreeFlyerDocking-v0" not in registry:
    register(
        id="FreeFlyerDocking-v0",
        entry_point="freeflyer_env.envs.docking:FreeFlyerDockingEnv",
        max_episode_steps=1200,  # 60 s at the default control_dt = 0.05 s
    )

if "FreeFlyerExcitation-v0" not in registry:
    # No max_episode_steps: the env truncates itself after its ``duration`` (default 20 s).
    register(
        id="FreeFlyerExcitation-v0",
        entry_point="freeflyer_env.envs.excitation:FreeFlyerExcitationEnv",
    )
