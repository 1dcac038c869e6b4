"""stable-baselines3 on a Gymnasium vector env: :class:`SB3VecEnvAdapter`, an SB3 ``VecEnv`` over
a same-step-autoreset :class:`gymnasium.vector.VectorEnv` (the native
:class:`~freeflyer_env.envs.excitation_vector.FreeFlyerExcitationVectorEnv`).

What SB3 expects from its ``VecEnv`` and how it is met:

* ``step_wait`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated | truncated``
  and, for a finished sub-env, the first observation of its next episode in ``obs`` (the vector
  env's same-step autoreset) and the last one in ``infos[i]["terminal_observation"]``;
  ``infos[i]["TimeLimit.truncated"]`` marks a truncation (PPO bootstraps its value then);
* ``infos[i]["episode"] = {"r", "l", "t"}`` at an episode's end, as SB3's ``Monitor`` writes it
  (return, length, wall time since the adapter was built), plus the keys of ``info_keywords``
  (default ``("error",)``: the episode's final error), so SB3's logger and the training callbacks
  read the same records as with Monitor-wrapped single envs;
* ``seed(s)`` / ``set_options`` apply at the next ``reset``, sub-env i getting ``s + i``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

__all__ = ["SB3VecEnvAdapter"]


class SB3VecEnvAdapter(VecEnv):
    """SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` with ``AutoresetMode.SAME_STEP``.

    Arguments:
        venv: the Gymnasium vector env (its ``metadata["autoreset_mode"]`` must be SAME_STEP).
        info_keywords: keys of the vector env's infos copied into each finished episode's info
            (the value of the step that ended it, from ``final_info``).
        return_key: a key of the vector env's infos whose values the episode returns
            (``infos[i]["episode"]["r"]``) sum instead of the rewards, e.g. the env's own
            reward under a reward transform (``"reward_raw"``,
            :class:`agents.residual_vector.CommonNoiseGroupsWrapper`); ``None``: the rewards.
    """

    def __init__(
        self, venv: Any, info_keywords: Sequence[str] = ("error",), return_key: str | None = None
    ) -> None:
        from gymnasium.vector import AutoresetMode

        mode = getattr(venv, "metadata", {}).get("autoreset_mode")
        if mode is not AutoresetMode.SAME_STEP:
            raise ValueError(f"venv: expected a vector env with AutoresetMode.SAME_STEP, got {mode!r}")
        self.venv = venv
        self.info_keywords = tuple(info_keywords)
        self.return_key = return_key
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        seeds = list(self._seeds)
        seed: Any = None if all(s is None for s in seeds) else seeds
        options = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.venv.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        if self.return_key is not None:
            if self.return_key not in infos:
                raise KeyError(f"return_key: the vector env's infos have no {self.return_key!r}")
            self._returns += np.asarray(infos[self.return_key], dtype=np.float64)
        else:
            self._returns += rewards
        self._lengths += 1
        out_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs = infos["final_obs"]
            final_info = infos["final_info"]
            now = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones).tolist():
                info = out_infos[i]
                info["terminal_observation"] = final_obs[i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                episode = {"r": float(self._returns[i]), "l": int(self._lengths[i]), "t": now}
                info["episode"] = episode
                for key in self.info_keywords:
                    if key in final_info:
                        info[key] = final_info[key][i]
                self._returns[i] = 0.0
                self._lengths[i] = 0
        return obs, rewards.astype(np.float32), dones, out_infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        envs = getattr(self.venv, "envs", None)
        if envs is None:
            return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]
        return [getattr(envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        envs = getattr(self.venv, "envs", None)
        if envs is None:
            raise AttributeError(f"set_attr: the vector env {type(self.venv).__name__} has no sub-envs")
        for i in self._get_indices(indices):
            setattr(envs[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        envs = getattr(self.venv, "envs", None)
        if envs is None:
            raise AttributeError(f"env_method: the vector env {type(self.venv).__name__} has no sub-envs")
        return [
            getattr(envs[i], method_name)(*method_args, **method_kwargs) for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
