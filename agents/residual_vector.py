"""The residual excitation on the native vector env: :class:`ResidualExcitationVectorWrapper`, the
transformation of :class:`agents.residual.ResidualExcitationWrapper` applied to all robots of
:class:`~freeflyer_env.envs.excitation_vector.FreeFlyerExcitationVectorEnv` at once (see
docs/sweeps.md#residual-training-on-the-native-vector-env).

Sub-env i runs the episodes that ``ResidualExcitationWrapper`` on ``FreeFlyerExcitation-v0`` runs
for the same seed and residual actions:

* its design is the information-optimal multisine of its current nominal robot
  (:class:`agents.residual.InformationOptimalDesigns`, keyed by preset name), chosen at every
  reset, autoresets included, and evaluated at the sub-env's own time (``infos["time"]``: 0 for
  a sub-env that has just been reset);
* the applied action is ``residual_action(b_i(t), r_i [+ hold_i], s)`` row by row
  (:func:`batch_residual_action`, the same IEEE operations as :func:`agents.residual.residual_action`);
* the optional hold is :func:`agents.residual.hold_wrench` of each row (:func:`batch_hold_wrench`);
* the observation is :func:`agents.residual.residual_observation` of each row, and so is
  ``infos["final_obs"][i]`` of a finished episode (with that episode's design at its last time).

The wrapper is a Gymnasium ``VectorWrapper`` with the vector env's same-step autoreset, so
:class:`agents.vec_adapter.SB3VecEnvAdapter` serves it to SB3 unchanged:
:func:`make_residual_native_venv` builds the pair, and :func:`make_residual_venv` chooses between it
(``vec="native"``) and :func:`agents.residual.make_residual_vec_env` (``"dummy"`` / ``"subproc"``)
with the ``make_venv`` signature of :func:`agents.train.train`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_to_rotation_matrix
from agents.barrier import SQRT3, batch_box_barrier_action
from agents.residual import (
    _CLOCK_OMEGA,
    CLOCK_LABELS,
    DEFAULT_RESIDUAL_SCALE,
    INFORMATION_FEATURES,
    RESIDUAL_EXTRA_LABELS,
    DesignGain,
    InformationOptimalDesigns,
    check_design_gain,
    check_gain_range,
    check_hold_frequency,
    check_nonnegative,
    check_residual_cost,
    check_residual_scale,
    check_tempo_range,
    log_uniform_scale,
    make_residual_vec_env,
    nominal_scale_features,
    saturation_bound,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "ActionRepeatVectorWrapper",
    "CommonNoiseGroupsWrapper",
    "ResidualExcitationVectorWrapper",
    "batch_clock_features",
    "batch_design_actions",
    "batch_gain_action",
    "batch_hold_wrench",
    "batch_residual_action",
    "batch_tempo_rates",
    "leave_one_out_rewards",
    "make_residual_native_venv",
    "make_residual_venv",
]


# ---------------------------------------------------------------------------- pure batched maps
def _batch_rows(base: ArrayLike, action: ArrayLike, name: str) -> tuple[FloatArray, FloatArray]:
    """``base`` and the policy's ``action`` (named ``name`` in errors) as float64 (n, 6) arrays of
    the same shape, the action finite; ``ValueError`` otherwise."""
    b = np.asarray(base, dtype=np.float64)
    r = np.asarray(action, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 6 or r.shape != b.shape:
        raise ValueError(f"base, {name}: expected shape (n, 6) each, got {b.shape} and {r.shape}")
    if not np.isfinite(r).all():
        raise ValueError(f"{name}: non-finite values in rows {np.flatnonzero(~np.isfinite(r).all(1))}")
    return b, r


def batch_residual_action(
    base: ArrayLike, residual: ArrayLike, scale: float, bound: FloatArray | None = None
) -> FloatArray:
    """:func:`agents.residual.residual_action` of every row: ``clip(base + scale · clip(residual,
    −1, 1), −u, u)``, (n, 6) each, ``u`` the rows' ``bound`` (n, 6) (default 1).  Element by
    element the same additions, products and clips, so each row equals the single map's result
    bit for bit."""
    b, r = _batch_rows(base, residual, "residual")
    s = float(scale)
    u = 1.0 if bound is None else bound
    return np.minimum(u, np.maximum(-u, b + s * np.minimum(1.0, np.maximum(-1.0, r))))


def batch_design_actions(
    amplitudes: FloatArray, angular_frequencies: FloatArray, phases: FloatArray, t: ArrayLike
) -> NDArray[np.float32]:
    """Each row's multisine ``clip(A sin(ω t + φ), −1, 1)`` as float32 (n, 6), row i at its own
    time ``t[i]`` [s] (or, ``t`` of shape (n, 6), per axis: the tempo policy's phase times);
    ``angular_frequencies`` are ``2π f`` [rad/s], so a row equals
    :meth:`adaptive.information.Multisine.action` at ``t[i]``."""
    tt = np.asarray(t, dtype=np.float64)
    tt = tt if tt.ndim == 2 else tt[:, None]
    a = amplitudes * np.sin(angular_frequencies * tt + phases)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def batch_gain_action(
    base: ArrayLike, actions: ArrayLike, gain_range: tuple[float, float], bound: FloatArray | None = None
) -> FloatArray:
    """:func:`agents.residual.gain_action` of every row (n, 6)."""
    b, r = _batch_rows(base, actions, "actions")
    u = 1.0 if bound is None else bound
    return np.clip(log_uniform_scale(r, gain_range) * b, -u, u)


def batch_tempo_rates(actions: ArrayLike, tempo_range: tuple[float, float]) -> FloatArray:
    """:func:`agents.residual.tempo_rates` of every row: (n, 2) tempo actions → (n, 6) rates."""
    r = np.asarray(actions, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 2 or not np.all(np.isfinite(r)):
        raise ValueError(f"actions: expected finite tempo rows (n, 2), got shape {r.shape}")
    return np.repeat(log_uniform_scale(r, tempo_range), 3, axis=1)


def batch_clock_features(
    angular_frequencies: FloatArray, phases: FloatArray, t: ArrayLike, design_time: ArrayLike | None = None
) -> FloatArray:
    """:func:`agents.residual.clock_features` of every row (n, 22), row i at its own time ``t[i]``
    (and its design's sinusoids at ``design_time[i]`` (n, 6) if given)."""
    tt = np.asarray(t, dtype=np.float64)[:, None]
    tau = tt if design_time is None else np.asarray(design_time, dtype=np.float64)
    arg = angular_frequencies * tau + phases
    clk = _CLOCK_OMEGA * tt
    return np.concatenate([np.sin(arg), np.cos(arg), np.sin(clk), np.cos(clk)], axis=1)


def batch_hold_wrench(
    obs: FloatArray,
    reference_p_I: FloatArray,
    mass: FloatArray,
    inertia: FloatArray,
    natural_frequency: float,
    angular_speed_threshold: float,
) -> FloatArray:
    """:func:`agents.residual.hold_wrench` of every row (n, 6) ``[τ; F]`` from the observations
    ``obs`` (n, ≥ 13), the reference positions (n, 3) and each robot's nominal mass and mean
    principal inertia ``tr J₀/3`` (n,): a critically damped position hold at ``ω_n`` and the spin
    damping above ``ω₀``.  Equal to the single map up to the rounding of its 3-vector products."""
    o = np.asarray(obs, dtype=np.float64)
    p = o[:, 0:3] - reference_p_I
    R = quat_to_rotation_matrix(o[:, 3:7])
    w, v = o[:, 7:10], o[:, 10:13]
    wn = float(natural_frequency)
    rt_p = np.einsum("nji,nj->ni", R, p)  # R_IBᵀ p
    out = np.empty((len(o), 6))
    out[:, 3:] = -mass[:, None] * (wn * wn * rt_p + 2.0 * wn * v)
    speed = np.sqrt(np.einsum("ni,ni->n", w, w))
    excess = speed - angular_speed_threshold
    spinning = excess > 0.0
    safe = np.where(spinning, speed, 1.0)[:, None]
    out[:, :3] = np.where(spinning[:, None], (-inertia * excess)[:, None] * w / safe, 0.0)
    return out


# ---------------------------------------------------------------------------- the wrapper
class ResidualExcitationVectorWrapper(VectorWrapper):
    """The native vector env driven by ``residual_action(design_i(t_i), actions_i, residual_scale)``.

    Arguments as :class:`agents.residual.ResidualExcitationWrapper`: ``residual_scale`` s in [0, 1],
    ``observe_design`` (observation gains :data:`agents.residual.RESIDUAL_EXTRA_LABELS`),
    ``designs`` (shared cache), ``hold_natural_frequency`` (0: no hold).  ``env`` is a
    :class:`~freeflyer_env.envs.excitation_vector.FreeFlyerExcitationVectorEnv`, possibly wrapped
    (``gymnasium.make_vec(EXCITATION_ID, num_envs=B)``).  ``infos["design_action"]`` and
    ``observe_clock`` (also :data:`agents.residual.CLOCK_LABELS`),
    ``infos["residual_action"]`` (B, 6) are the design's action of the step and the residual
    actually added (after the clips), for every sub-env, also in ``final_info`` of finished ones.
    """

    def __init__(
        self,
        env: VectorEnv,
        residual_scale: float = DEFAULT_RESIDUAL_SCALE,
        observe_design: bool = True,
        designs: InformationOptimalDesigns | None = None,
        hold_natural_frequency: float = 0.0,
        box_barrier: bool = False,
        residual_cost: float = 0.0,
        information_weight: float = 0.0,
        observe_clock: bool = False,
        saturation_margin_sigmas: float = 0.0,
        design_gain: DesignGain = 1.0,
        gain_range: tuple[float, float] | None = None,
        tempo_range: tuple[float, float] | None = None,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        subs = getattr(base, "envs", None)
        if (
            subs is None
            or base.metadata.get("autoreset_mode") is not AutoresetMode.SAME_STEP
            or not all(hasattr(subs[0], a) for a in ("nominal", "nominal_name", "reference"))
        ):
            raise ValueError(
                "env: expected the native FreeFlyerExcitation-v0 vector env (same-step autoreset, "
                f"sub-envs with nominal, nominal_name, reference), got {base!r}"
            )
        self._subs = subs
        self.residual_scale = check_residual_scale(residual_scale)
        self.gain_range = None if gain_range is None else check_gain_range(gain_range)
        if self.gain_range is not None and hold_natural_frequency:
            raise ValueError("gain_range: a gain policy has no hold (hold_natural_frequency must be 0)")
        self.tempo_range = None if tempo_range is None else check_tempo_range(tempo_range)
        if self.tempo_range is not None and self.gain_range is None:
            raise ValueError("tempo_range: a tempo action is part of a gain policy (set gain_range too)")
        self.hold_natural_frequency = check_hold_frequency(hold_natural_frequency)
        if self.hold_natural_frequency > 0.0 and self.residual_scale == 0.0:
            raise ValueError("hold_natural_frequency: a hold needs residual_scale > 0")
        self.observe_design = bool(observe_design)
        self.observe_clock = bool(observe_clock)
        self.saturation_margin_sigmas = check_nonnegative(
            saturation_margin_sigmas, "saturation_margin_sigmas"
        )
        if self.observe_clock and not self.observe_design:
            raise ValueError("observe_clock: the clock observation needs observe_design=True")
        self.box_barrier = bool(box_barrier)
        self.residual_cost = check_residual_cost(residual_cost)
        self.information_weight = check_residual_cost(information_weight, "information_weight")
        self.designs = designs if designs is not None else InformationOptimalDesigns(gain=design_gain)
        if self.designs.gain != check_design_gain(design_gain):
            raise ValueError(f"design_gain: {design_gain} differs from the designs' gain {self.designs.gain}")
        B = self.num_envs
        self._n_act = 6 if self.tempo_range is None else 8
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(self._n_act,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, B)
        if self.observe_design:
            n = env.single_observation_space.shape[0] + len(RESIDUAL_EXTRA_LABELS)
            n += len(CLOCK_LABELS) if self.observe_clock else 0
            self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
            self.observation_space = batch_space(self.single_observation_space, B)
        self._names: list[str | None] = [None] * B
        self._amp = np.zeros((B, 6))
        self._omega = np.zeros((B, 6))
        self._phase = np.zeros((B, 6))
        self._features = np.zeros((B, 2))
        self._ref = np.zeros((B, 3))
        self._mass = np.ones(B)
        self._inertia = np.ones(B)
        self._unit = np.ones((B, 6))
        self._threshold = float(subs[0].max_angular_speed)
        self._limits = np.ones((B, 6))
        self._brake = np.ones(B)
        self._push = np.ones(B)
        self._half_width = float(subs[0].workspace_half_width)
        self._dt = float(subs[0].control_dt)
        self._com = np.zeros((B, 3))
        self._com_uncertainty = float(subs[0].com_offset_m) if subs[0].randomize else 0.0
        self._base = np.zeros((B, 6), dtype=np.float32)
        self._tau = np.zeros((B, 6))  # the design's phase time per axis [s] (the tempo policy's)
        self._bound: FloatArray | None = np.ones((B, 6)) if self.saturation_margin_sigmas > 0.0 else None
        self._last_obs: FloatArray | None = None

    @property
    def envs(self) -> list[Any]:
        """The vector env's sub-envs (SB3's ``get_attr`` / ``env_method`` reach them)."""
        return self._subs

    @property
    def design_names(self) -> list[str | None]:
        """The nominal preset name of each sub-env's current design (None before the first reset)."""
        return list(self._names)

    def _start_episode(self, i: int) -> None:
        """Sub-env i has just been reset: its design, nominal features and hold constants."""
        sub = self._subs[i]
        design = self.designs.for_env(sub)
        self._names[i] = sub.nominal_name
        self._amp[i] = design.amplitudes
        self._omega[i] = 2.0 * np.pi * design.frequencies_hz
        self._phase[i] = design.phases_rad
        nom = sub.nominal
        self._features[i] = nominal_scale_features(nom)
        if self._bound is not None:
            act = sub.actuators
            self._bound[i] = saturation_bound(act.limits, act.noise_std, self.saturation_margin_sigmas)
        if self.hold_natural_frequency > 0.0 or self.box_barrier:
            self._ref[i] = sub.reference[:3]
            self._mass[i] = float(nom.mass)
            self._inertia[i] = float(np.trace(nom.inertia_B)) / 3.0
            self._unit[i] = self.residual_scale * np.asarray(sub.actuators.limits, dtype=np.float64)
        if self.box_barrier:  # agents.barrier.BarrierConstants.from_env, row i
            m_lo, m_hi = (float(x) for x in sub.mass_scale)
            self._limits[i] = np.asarray(sub.actuators.limits, dtype=np.float64)
            force = float(self._limits[i, 3:].min())
            self._brake[i] = force / (SQRT3 * float(nom.mass) * m_hi)
            self._push[i] = SQRT3 * force / (float(nom.mass) * m_lo)
            self._com[i] = nom.com_B

    def _observation(
        self, obs: FloatArray, base: ArrayLike, features: FloatArray, clock: FloatArray | None = None
    ) -> FloatArray:
        if not self.observe_design:
            return obs
        parts = [obs, base, features] if clock is None else [obs, base, features, clock]
        return np.concatenate(parts, axis=-1, dtype=np.float64)

    def _clock(self, t: ArrayLike, rows: Any = slice(None)) -> FloatArray | None:
        if not self.observe_clock:
            return None
        tau = None if self.tempo_range is None else self._tau[rows]
        return batch_clock_features(self._omega[rows], self._phase[rows], t, tau)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        for i in range(self.num_envs):
            self._start_episode(i)
        self._tau[:] = 0.0
        self._base = batch_design_actions(self._amp, self._omega, self._phase, np.zeros(self.num_envs))
        self._last_obs = obs
        clock = self._clock(np.zeros(self.num_envs))
        return self._observation(obs, self._base, self._features, clock), info

    def actions(self, actions: ArrayLike) -> FloatArray:
        """The applied normalised actions (B, 6) for the residual ``actions`` (B, 6) (a tempo
        policy's (B, 8): its gains, then its tempos)."""
        if self._last_obs is None:
            raise RuntimeError("step: call reset() before the first step of the vector env")
        r = np.asarray(actions, dtype=np.float64)
        if r.shape != (self.num_envs, self._n_act):
            kind = "residuals" if self._n_act == 6 else "6 gains, 2 tempos"
            expected = f"({self.num_envs}, {self._n_act}) ({kind})"
            raise ValueError(f"actions: expected shape {expected}, got {r.shape}")
        r = r[:, :6]
        if self.hold_natural_frequency > 0.0:
            hold = batch_hold_wrench(
                self._last_obs, self._ref, self._mass, self._inertia, self.hold_natural_frequency,
                self._threshold,
            )  # fmt: skip
            r = r + hold / self._unit
        if self.gain_range is not None:
            a = batch_gain_action(self._base, r, self.gain_range, self._bound)
        else:
            a = batch_residual_action(self._base, r, self.residual_scale, self._bound)
        if self.box_barrier:
            a = batch_box_barrier_action(
                a, self._last_obs, self._ref, self._half_width, self._limits, self._brake, self._push,
                self._dt, self._inertia, self._threshold, self._com, self._com_uncertainty, self._bound,
            )  # fmt: skip
        return a

    def step(self, actions: ArrayLike):
        a = self.actions(actions)
        base = self._base
        obs, rewards, terminated, truncated, infos = self.env.step(a)
        if self.residual_cost > 0.0:
            r = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
            cost = -self.residual_cost * np.mean(r * r, axis=1)
            infos["reward_residual"], infos["_reward_residual"] = cost, np.ones(self.num_envs, dtype=bool)
            rewards = rewards + cost
        done = terminated | truncated
        if self.tempo_range is not None:  # the phase time advanced at the step's rates
            rates = batch_tempo_rates(np.asarray(actions, dtype=np.float64)[:, 6:], self.tempo_range)
            self._tau = self._tau + rates * self._dt
        if self.information_weight > 0.0:
            after = obs[:, INFORMATION_FEATURES].sum(axis=1)
            for i in np.flatnonzero(done).tolist():  # the ended episode's last observation
                after[i] = np.sum(infos["final_obs"][i][INFORMATION_FEATURES])
            before = self._last_obs[:, INFORMATION_FEATURES].sum(axis=1)
            gain = self.information_weight * 10.0 * (after - before)
            infos["reward_information"] = gain
            infos["_reward_information"] = np.ones(self.num_envs, dtype=bool)
            rewards = rewards + gain
        infos["design_action"], infos["_design_action"] = base, np.ones(self.num_envs, dtype=bool)
        infos["residual_action"] = a - base
        infos["_residual_action"] = infos["_design_action"].copy()
        if done.any():
            idx = np.flatnonzero(done)
            final_info = infos["final_info"]
            for key in ("design_action", "residual_action"):
                final_info[key], final_info[f"_{key}"] = infos[key].copy(), done.copy()
            # the finished episodes' last observations, with their own design at their last time
            t_end = final_info["time"][idx]
            tau_end = t_end if self.tempo_range is None else self._tau[idx]
            base_end = batch_design_actions(self._amp[idx], self._omega[idx], self._phase[idx], tau_end)
            clock_end = self._clock(t_end, idx)
            final_obs = infos["final_obs"]
            for j, i in enumerate(idx.tolist()):
                c = None if clock_end is None else clock_end[j]
                final_obs[i] = self._observation(final_obs[i], base_end[j], self._features[i], c)
                self._start_episode(i)
            self._tau[idx] = np.asarray(infos["time"], dtype=np.float64)[idx, None]
        tau = infos["time"] if self.tempo_range is None else self._tau
        self._base = batch_design_actions(self._amp, self._omega, self._phase, tau)
        self._last_obs = obs
        out = self._observation(obs, self._base, self._features, self._clock(infos["time"]))
        return out, rewards, terminated, truncated, infos


class ActionRepeatVectorWrapper(VectorWrapper):
    """Each action of the policy held for ``repeat`` steps of the wrapped same-step-autoreset
    vector env (temporal abstraction: the policy decides every ``repeat · control_dt``).

    The reward of a decision is the sum of the rewards of its steps, up to and including the step
    that ends the sub-env's episode; ``terminated`` / ``truncated`` are those of that step, and
    ``infos["final_obs"]`` / ``infos["final_info"]`` keep the ended episode's last observation and
    info.  A sub-env whose episode ends inside a decision goes on, for the decision's remaining
    steps, in its next episode with the held action (the price of stepping every robot together);
    the steps' rewards there are not counted.  With episodes a multiple of ``repeat`` steps long
    that happens only after early terminations.  :func:`agents.evaluate.learned_strategy` holds the
    action the same way on a single env (config ``"action_repeat"``)."""

    def __init__(self, env: VectorEnv, repeat: int) -> None:
        super().__init__(env)
        if isinstance(repeat, bool) or not isinstance(repeat, int | np.integer) or repeat < 1:
            raise ValueError(f"action_repeat: expected an integer >= 1 (env steps), got {repeat!r}")
        self.repeat = int(repeat)

    def step(self, actions: ArrayLike):
        B = self.num_envs
        total = np.zeros(B)
        ended = np.zeros(B, dtype=bool)
        term_out = np.zeros(B, dtype=bool)
        trunc_out = np.zeros(B, dtype=bool)
        final_obs = np.empty(B, dtype=object)
        final_info: dict[str, Any] = {}
        for _ in range(self.repeat):
            obs, rewards, terminated, truncated, infos = self.env.step(actions)
            live = ~ended
            total[live] += np.asarray(rewards, dtype=np.float64)[live]
            done = (terminated | truncated) & live
            if done.any():
                term_out |= terminated & done
                trunc_out |= truncated & done
                fi = infos["final_info"]
                for i in np.flatnonzero(done).tolist():
                    final_obs[i] = infos["final_obs"][i]
                    for key, value in fi.items():
                        if key.startswith("_") or not isinstance(value, np.ndarray) or len(value) != B:
                            continue
                        if key not in final_info:
                            final_info[key] = np.zeros_like(value)
                            final_info[f"_{key}"] = np.zeros(B, dtype=bool)
                        final_info[key][i] = value[i]
                        final_info[f"_{key}"][i] = True
                ended |= done
        out = dict(infos)
        if ended.any():
            out["final_obs"], out["final_info"] = final_obs, final_info
            out["_final_obs"] = out["_final_info"] = ended.copy()
        else:
            out.pop("final_obs", None)
            out.pop("final_info", None)
        return obs, total, term_out, trunc_out, out


#: The last word of the group generator's seed (:class:`CommonNoiseGroupsWrapper`), so its episode
#: seeds are no sub-env's own stream.
GROUP_SEED_KEY = 0xC0_4D_0B


def leave_one_out_rewards(rewards: ArrayLike, group_size: int) -> FloatArray:
    """Each reward minus the mean of the other rewards of its group (consecutive groups of
    ``group_size`` rows): ``r_i − Σ_{j≠i} r_j / (G − 1)``, the leave-one-out baseline of
    REINFORCE (RLOO).  The baseline does not depend on row i's own action, so the policy gradient
    keeps its expectation; its rows sum to 0 within a group."""
    r = np.asarray(rewards, dtype=np.float64)
    G = int(group_size)
    if r.ndim != 1 or G < 2 or r.shape[0] % G:
        raise ValueError(f"rewards, group_size: expected a 1-d array in groups of G >= 2, got {r.shape}, {G}")
    g = r.reshape(-1, G)
    others = (g.sum(axis=1, keepdims=True) - g) / (G - 1)
    return (g - others).reshape(-1)


class CommonNoiseGroupsWrapper(VectorWrapper):
    """Paired episodes for a one-decision-per-episode policy (docs/sweeps.md#common-noise-groups):
    the sub-envs in consecutive groups of ``group_size`` G start every episode from the same reset
    seed, so a group's robots, start states and noise streams (actuation noise, disturbances, the
    draws of every step) are the same, and only their actions differ.  Each reward is then
    :func:`leave_one_out_rewards` of its group's: the noise, 83–100 % of the spread of the final
    error between episodes of one preset (docs/sweeps.md#the-robot-or-the-noise), cancels out of
    the comparison of the G actions.  ``infos["reward_raw"]`` keeps the env's own rewards (the
    learning curve's returns, :class:`agents.vec_adapter.SB3VecEnvAdapter` ``return_key``).

    The wrapped env is an :class:`ActionRepeatVectorWrapper` whose ``repeat`` is the episode's
    length, so every sub-env ends its episode at every decision; after each decision every
    sub-env is reset with its group's next seed (from a generator seeded by ``reset(seed=s)``),
    which replaces the vector env's own autoreset (a list of seeds: its first).  Training only:
    the evaluation runs each held-out seed once."""

    def __init__(self, env: VectorEnv, group_size: int) -> None:
        super().__init__(env)
        if isinstance(group_size, bool) or not isinstance(group_size, int | np.integer) or group_size < 2:
            raise ValueError(f"common_noise_groups: expected an integer >= 2, got {group_size!r}")
        if env.num_envs % int(group_size):
            raise ValueError(
                f"common_noise_groups: {group_size} does not divide the {env.num_envs} sub-envs (n_envs)"
            )
        repeat = getattr(env, "repeat", None)
        steps = getattr(env.unwrapped, "episode_steps", None)
        if repeat is None or steps is None or int(repeat) != int(steps):
            raise ValueError(
                f"common_noise_groups: needs one decision per episode (action_repeat = the episode's "
                f"{steps} steps), got action_repeat {repeat}"
            )
        self.group_size = int(group_size)
        self._groups = env.num_envs // self.group_size
        self._rng = np.random.default_rng()
        #: The reset seed of each sub-env's current episode (the same within a group).
        self.episode_seeds: list[int] = []

    def _group_seeds(self) -> list[int]:
        seeds = self._rng.integers(0, 2**31 - 1, size=self._groups)
        self.episode_seeds = np.repeat(seeds, self.group_size).tolist()
        return list(self.episode_seeds)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, list | tuple):  # (SB3's VecEnv.seed(s) gives s, s + 1, ...: s seeds it)
            seed = seed[0] if seed else None
        self._rng = np.random.default_rng(None if seed is None else [int(seed), GROUP_SEED_KEY])
        return self.env.reset(seed=self._group_seeds(), options=options)

    def step(self, actions: ArrayLike):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        if not np.all(terminated | truncated):
            raise RuntimeError("common_noise_groups: a sub-env's episode outlived its decision")
        raw = np.asarray(rewards, dtype=np.float64)
        out = dict(infos)
        out["reward_raw"], out["_reward_raw"] = raw.copy(), np.ones(self.num_envs, dtype=bool)
        obs, _ = self.env.reset(seed=self._group_seeds())
        return obs, leave_one_out_rewards(raw, self.group_size), terminated, truncated, out


# ---------------------------------------------------------------------------- SB3 vector envs
def make_residual_native_venv(
    n_envs: int,
    seed: int,
    residual_scale: float = DEFAULT_RESIDUAL_SCALE,
    hold_natural_frequency: float = 0.0,
    env_kwargs: dict[str, Any] | None = None,
    backend: str | None = "auto",
    designs: InformationOptimalDesigns | None = None,
    box_barrier: bool = False,
    residual_cost: float = 0.0,
    information_weight: float = 0.0,
    observe_clock: bool = False,
    saturation_margin_sigmas: float = 0.0,
    design_gain: DesignGain = 1.0,
    gain_range: tuple[float, float] | None = None,
    action_repeat: int = 1,
    tempo_range: tuple[float, float] | None = None,
    common_noise_groups: int = 1,
):
    """An SB3 ``VecEnv`` of the residual on the native vector env
    (:class:`ResidualExcitationVectorWrapper` through :class:`agents.vec_adapter.SB3VecEnvAdapter`,
    ``info_keywords=("error",)``), sub-env i seeded with ``seed + i`` at its first reset: the
    episodes of :func:`agents.residual.make_residual_vec_env` with the same arguments.
    ``common_noise_groups`` G > 1 pairs them instead (:class:`CommonNoiseGroupsWrapper`)."""
    from agents.vec_adapter import SB3VecEnvAdapter
    from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv

    venv = FreeFlyerExcitationVectorEnv(n_envs, backend=backend, **dict(env_kwargs or {}))
    wrapped = ResidualExcitationVectorWrapper(
        venv,
        residual_scale=residual_scale,
        designs=designs,
        hold_natural_frequency=hold_natural_frequency,
        box_barrier=box_barrier,
        residual_cost=residual_cost,
        information_weight=information_weight,
        observe_clock=observe_clock,
        saturation_margin_sigmas=saturation_margin_sigmas,
        design_gain=design_gain,
        gain_range=gain_range,
        tempo_range=tempo_range,
    )
    if action_repeat != 1:
        wrapped = ActionRepeatVectorWrapper(wrapped, action_repeat)
    if common_noise_groups != 1:
        wrapped = CommonNoiseGroupsWrapper(wrapped, common_noise_groups)
        adapter = SB3VecEnvAdapter(wrapped, info_keywords=("error",), return_key="reward_raw")
        adapter.seed(seed)
        return adapter
    adapter = SB3VecEnvAdapter(wrapped, info_keywords=("error",))
    adapter.seed(seed)
    return adapter


def make_residual_venv(
    n_envs: int,
    seed: int,
    env_kwargs: dict[str, Any],
    residual_scale: float = DEFAULT_RESIDUAL_SCALE,
    vec: str = "native",
    hold_natural_frequency: float = 0.0,
    box_barrier: bool = False,
    residual_cost: float = 0.0,
    information_weight: float = 0.0,
    observe_clock: bool = False,
    saturation_margin_sigmas: float = 0.0,
    design_gain: DesignGain = 1.0,
    gain_range: tuple[float, float] | None = None,
    action_repeat: int = 1,
    tempo_range: tuple[float, float] | None = None,
    common_noise_groups: int = 1,
):
    """The residual's SB3 vector env for ``vec`` in ``("native", "dummy", "subproc")``: the native
    vector env (:func:`make_residual_native_venv`) or SB3's vector envs of wrapped single envs
    (:func:`agents.residual.make_residual_vec_env`), with the latter's signature."""
    if vec == "native":
        return make_residual_native_venv(
            n_envs,
            seed,
            residual_scale,
            hold_natural_frequency,
            env_kwargs=env_kwargs,
            box_barrier=box_barrier,
            residual_cost=residual_cost,
            information_weight=information_weight,
            observe_clock=observe_clock,
            saturation_margin_sigmas=saturation_margin_sigmas,
            design_gain=design_gain,
            gain_range=gain_range,
            action_repeat=action_repeat,
            tempo_range=tempo_range,
            common_noise_groups=common_noise_groups,
        )
    if common_noise_groups != 1:
        raise ValueError("common_noise_groups: only the native vector env (vec='native') pairs episodes")
    if action_repeat != 1:
        raise ValueError("action_repeat: only the native vector env (vec='native') repeats actions")
    if vec not in ("dummy", "subproc"):
        raise ValueError(f"vec: expected 'native', 'dummy' or 'subproc' for a residual policy, got {vec!r}")
    return make_residual_vec_env(
        n_envs, seed, env_kwargs, residual_scale, vec, hold_natural_frequency, box_barrier, residual_cost,
        information_weight, observe_clock, saturation_margin_sigmas, design_gain, gain_range, tempo_range,
    )  # fmt: skip
