"""Gymnasium environments of a free-flying robot in micro-gravity with payload grasps."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["DOCKING_ID", "ENV_IDS", "EXCITATION_ID", "FREEFLYER_ID"]

#: ``FreeFlyer-v0``: hold a pose while payloads are grasped (:mod:`freeflyer_env.envs.freeflyer`).
FREEFLYER_ID = "FreeFlyer-v0"
#: ``FreeFlyerDocking-v0``: pick up a payload and dock (:mod:`freeflyer_env.envs.docking`).
DOCKING_ID = "FreeFlyerDocking-v0"
#: ``FreeFlyerExcitation-v0``: excite the robot for its estimator (:mod:`freeflyer_env.envs.excitation`).
EXCITATION_ID = "FreeFlyerExcitation-v0"
#: Every environment ID registered by ``import freeflyer_env``.
ENV_IDS: tuple[str, ...] = (FREEFLYER_ID, DOCKING_ID, EXCITATION_ID)

if FREEFLYER_ID not in registry:
    register(
        id=FREEFLYER_ID,
        entry_point="freeflyer_env.envs.freeflyer:FreeFlyerEnv",
        max_episode_steps=400,  # 20 s at the default control_dt = 0.05 s
    )

if DOCKING_ID not in registry:
    register(
        id=DOCKING_ID,
        entry_point="freeflyer_env.envs.docking:FreeFlyerDockingEnv",
        max_episode_steps=1200,  # 60 s at the default control_dt = 0.05 s
    )

if EXCITATION_ID not in registry:
    # No max_episode_steps: the env truncates itself after its ``duration`` (default 20 s).
    # ``gymnasium.make_vec`` gives the native vector env (batched simulation and estimation).
    register(
        id=EXCITATION_ID,
        entry_point="freeflyer_env.envs.excitation:FreeFlyerExcitationEnv",
        vector_entry_point="freeflyer_env.envs.excitation_vector:FreeFlyerExcitationVectorEnv",
    )
