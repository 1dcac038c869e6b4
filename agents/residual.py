"""Residual excitation: the information-optimal multisine of the episode's nominal robot plus a
learned, bounded correction (see docs/sweeps.md#residual-excitation).

The open-loop information-optimal multisine (:func:`agents.baselines.information_optimal_multisine`,
cached per preset) is the most accurate designed excitation on the heavy presets but, designed on
the nominal body, it lets some randomised robots drift out of the box or spin up.  A residual policy
starts from that design and only learns the correction:

    a_k = clip(b(t_k) + s · clip(r_k, −1, 1), −1, 1)

with ``b`` the episode's design (normalised action), ``r_k`` the policy's action in ``[−1, 1]^6``
and ``s`` the residual scale (:data:`DEFAULT_RESIDUAL_SCALE`).  A zero residual is the design
itself, bit for bit, so an untrained residual policy (SB3 initialises the action mean near 0)
starts at the designed excitation and PPO only has to learn to keep the robot in the box and to
excite what the design missed.

The policy observes the env's 35 entries plus :data:`RESIDUAL_EXTRA_LABELS`: the design's current
action ``b(t_k)`` (the phase of the excitation) and the nominal robot's scale (``log10 m₀``,
``log10 tr J₀``), which tells the policy which design is running.

* :class:`ResidualExcitationWrapper` — the gymnasium wrapper (on ``FreeFlyerExcitation-v0``,
  through its public properties ``nominal``, ``nominal_name`` and ``time`` only);
* :func:`residual_action`, :func:`residual_observation` — the two pure maps it applies (also
  used by :func:`agents.evaluate.learned_strategy` to run a trained residual policy);
* :func:`train_residual` and ``python -m agents.residual`` — PPO on the wrapped env, with the
  options of :mod:`agents.train` plus ``--residual-scale``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.inertia import InertialParameters
from agents.barrier import BarrierConstants, box_barrier_action, check_nonnegative, saturation_bound
from agents.baselines import Multisine, information_optimal_multisine, load_information_optimal

FloatArray = NDArray[np.float64]

__all__ = [
    "CLOCK_FREQUENCIES_HZ",
    "CLOCK_LABELS",
    "DEFAULT_RESIDUAL_SCALE",
    "INFORMATION_FEATURES",
    "RESIDUAL_EXTRA_LABELS",
    "SATURATION_MARGIN_SIGMAS",
    "InformationOptimalDesigns",
    "ResidualExcitationWrapper",
    "check_tempo_range",
    "clock_features",
    "gain_action",
    "residual_action",
    "residual_observation",
    "saturation_bound",
    "tempo_rates",
    "train_residual",
]

#: Default residual scale s: the correction can move each normalised axis by up to a quarter of its
#: limit (enough to cancel the slow drift of a mis-sized design; a full-scale residual would let
#: PPO's exploration noise dominate the design again).
DEFAULT_RESIDUAL_SCALE = 0.25
#: Entries appended to the env's observation (in this order).
RESIDUAL_EXTRA_LABELS: tuple[str, ...] = (
    *(f"design.{a}" for a in ("tau_x", "tau_y", "tau_z", "F_x", "F_y", "F_z")),
    "nominal.log10_mass",
    "nominal.log10_trace_inertia",
)
#: The saturation margin of the shipped policy and of its zero-residual baseline, in actuation-noise
#: standard deviations (:func:`saturation_bound`): below 3 σ the env's clip acts on 0.13 % of the
#: draws.
SATURATION_MARGIN_SIGMAS = 3.0
#: Fixed clock frequencies [Hz] of the optional clock observation (log-spaced across the designs'
#: band, :data:`adaptive.information.FREQ_BOUNDS_HZ` = 0.05–1 Hz).
CLOCK_FREQUENCIES_HZ: tuple[float, ...] = (0.05, 0.1, 0.2, 0.4, 0.8)
#: Entries appended after :data:`RESIDUAL_EXTRA_LABELS` with ``observe_clock=True`` (in this order):
#: the design's unit sinusoids ``sin(ω_i t + φ_i)``, ``cos(ω_i t + φ_i)`` per axis (also on the axes
#: the design leaves unexcited) and ``sin``, ``cos`` of ``2π f t`` for the fixed clocks.
CLOCK_LABELS: tuple[str, ...] = (
    *(f"design_sin.{a}" for a in ("tau_x", "tau_y", "tau_z", "F_x", "F_y", "F_z")),
    *(f"design_cos.{a}" for a in ("tau_x", "tau_y", "tau_z", "F_x", "F_y", "F_z")),
    *(f"clock_sin.{f:g}Hz" for f in CLOCK_FREQUENCIES_HZ),
    *(f"clock_cos.{f:g}Hz" for f in CLOCK_FREQUENCIES_HZ),
)
_CLOCK_OMEGA = 2.0 * np.pi * np.array(CLOCK_FREQUENCIES_HZ)


# ---------------------------------------------------------------------------- pure maps
def residual_action(
    base: ArrayLike, residual: ArrayLike, scale: float, bound: ArrayLike | None = None
) -> FloatArray:
    """``clip(base + scale · clip(residual, −1, 1), −u, u)`` (normalised actions, (6,)), with ``u``
    the per-axis ``bound`` (default 1: the actuator limits; see :func:`saturation_bound`).

    ``base`` is the design's action, ``residual`` the policy's.  With the default bound a zero
    residual returns ``base`` unchanged (the sum with 0.0 and the clip of values already in
    [−1, 1] are exact)."""
    b = np.asarray(base, dtype=np.float64)
    r = np.asarray(residual, dtype=np.float64)
    if b.shape != (6,) or r.shape != (6,):
        raise ValueError(f"base, residual: expected shape (6,) each, got {b.shape} and {r.shape}")
    rs = r.tolist()  # scalar arithmetic on Python floats: this runs every step
    if not all(map(math.isfinite, rs)):
        raise ValueError(f"residual: contains non-finite values {rs}")
    s = float(scale)
    us = [1.0] * 6 if bound is None else np.broadcast_to(np.asarray(bound, dtype=np.float64), (6,)).tolist()
    return np.array(
        [
            min(u, max(-u, bi + s * min(1.0, max(-1.0, ri))))
            for bi, ri, u in zip(b.tolist(), rs, us, strict=True)
        ]
    )


def _check_positive_range(value: Any, name: str, symbol: str) -> tuple[float, float]:
    """``value`` as ``(lo, hi)`` with 0 < lo < hi finite; a ``ValueError`` naming ``name`` otherwise."""
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected ({symbol}_lo, {symbol}_hi), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise ValueError(f"{name}: expected finite 0 < {symbol}_lo < {symbol}_hi, got {value!r}")
    return lo, hi


def log_uniform_scale(action: ArrayLike, value_range: tuple[float, float]) -> FloatArray:
    """``lo (hi/lo)^((clip(action, −1, 1) + 1)/2)`` elementwise: an action in [−1, 1] mapped
    log-uniformly onto ``value_range`` (0 the geometric mean), the gain and tempo policies' map."""
    lo, hi = value_range
    return lo * np.exp(0.5 * (np.clip(action, -1.0, 1.0) + 1.0) * math.log(hi / lo))


def check_gain_range(gain_range: Any) -> tuple[float, float]:
    """``gain_range`` as ``(g_lo, g_hi)`` with 0 < g_lo < g_hi finite; ``ValueError`` otherwise."""
    return _check_positive_range(gain_range, "gain_range", "g")


def gain_action(
    base: ArrayLike, action: ArrayLike, gain_range: tuple[float, float], bound: ArrayLike | None = None
) -> FloatArray:
    """The gain policy's map: ``clip(g · base, −u, u)`` per axis with the gain
    ``g = g_lo (g_hi/g_lo)^((clip(action, −1, 1) + 1)/2)`` (log-uniform over ``gain_range``: an
    action of 0 is the geometric mean) and ``u`` the per-axis ``bound`` (default 1).

    The policy modulates how loud each axis of the design is, state by state; the design keeps
    the frequencies and phases (docs/sweeps.md#the-clock-observation-and-the-gain-policy)."""
    b = np.asarray(base, dtype=np.float64)
    r = np.asarray(action, dtype=np.float64)
    if b.shape != (6,) or r.shape != (6,):
        raise ValueError(f"base, action: expected shape (6,) each, got {b.shape} and {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"action: contains non-finite values {r.tolist()}")
    g = log_uniform_scale(r, gain_range)
    u = 1.0 if bound is None else np.asarray(bound, dtype=np.float64)
    return np.clip(g * b, -u, u)


def check_tempo_range(tempo_range: Any) -> tuple[float, float]:
    """``tempo_range`` as ``(k_lo, k_hi)`` with 0 < k_lo < k_hi finite; ``ValueError`` otherwise."""
    return _check_positive_range(tempo_range, "tempo_range", "k")


def tempo_rates(action: ArrayLike, tempo_range: tuple[float, float]) -> FloatArray:
    """The tempo policy's rates (6,) from its tempo action ``[a_τ, a_F]`` (2,): the design's phase
    time runs at ``k = k_lo (k_hi/k_lo)^((clip(a, −1, 1) + 1)/2)`` times the time on the torque and
    on the force axes (log-uniform, as :func:`gain_action`; an action of 0 is the geometric mean).
    A rate k plays the design's sinusoids at k times their frequencies, phase-continuously
    (docs/sweeps.md#the-tempo-policy)."""
    r = np.asarray(action, dtype=np.float64)
    if r.shape != (2,) or not np.all(np.isfinite(r)):
        raise ValueError(f"action: expected 2 finite tempo entries (torques, forces), got {r.tolist()}")
    return np.repeat(log_uniform_scale(r, tempo_range), 3)


def nominal_scale_features(nominal: InertialParameters) -> FloatArray:
    """``[log10 m₀, log10 tr J₀]`` of the nominal robot (kg, kg m² about B), (2,)."""
    return np.array([math.log10(nominal.mass), math.log10(float(np.trace(nominal.inertia_B)))])


def residual_observation(obs: ArrayLike, base: ArrayLike, nominal_features: ArrayLike) -> FloatArray:
    """The residual policy's observation: the env's ``obs``, the design's action ``base`` and the
    nominal scale ``nominal_features`` (:func:`nominal_scale_features`, computed once an episode)."""
    return np.concatenate([obs, base, nominal_features], dtype=np.float64)


def clock_features(
    angular_frequencies: ArrayLike, phases: ArrayLike, t: float, design_time: ArrayLike | None = None
) -> FloatArray:
    """The clock observation (:data:`CLOCK_LABELS`, (22,)) at time ``t`` [s] of a design with
    angular frequencies ``2π f`` [rad/s] and phases [rad] (6,) each: phase information a policy can
    turn into a multisine of its own with a linear map (an MLP cannot easily make a slow sinusoid
    from the time left alone).  ``design_time`` (6,) [s], the tempo policy's per-axis phase time,
    replaces ``t`` in the design's sinusoids (the fixed clocks keep ``t``)."""
    tau = float(t) if design_time is None else np.asarray(design_time, dtype=np.float64)
    arg = np.asarray(angular_frequencies, dtype=np.float64) * tau + np.asarray(phases, dtype=np.float64)
    clk = _CLOCK_OMEGA * float(t)
    return np.concatenate([np.sin(arg), np.cos(arg), np.sin(clk), np.cos(clk)])


def check_residual_scale(scale: float) -> float:
    """``scale`` as a float in [0, 1]; ``ValueError`` naming ``residual_scale`` otherwise."""
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"residual_scale: expected a number in [0, 1], got {scale!r}") from None
    if not (0.0 <= s <= 1.0):
        raise ValueError(f"residual_scale: expected a number in [0, 1], got {scale!r}")
    return s


#: A design gain: one scale of every amplitude, or ``(torque gain, force gain)``.
DesignGain = float | tuple[float, float]


def check_design_gain(gain: Any) -> DesignGain:
    """``gain`` as a finite float ≥ 1, or a pair ``(torque gain, force gain)`` of them
    (:class:`InformationOptimalDesigns`); a pair of equal gains is that one float.  ``ValueError``
    otherwise."""

    def one(g: Any) -> float:
        x = check_nonnegative(g, "design_gain")
        if x < 1.0:
            raise ValueError(f"design_gain: expected numbers >= 1 (scales of the amplitudes), got {gain!r}")
        return x

    if isinstance(gain, list | tuple | np.ndarray):
        if len(gain) != 2:
            raise ValueError(f"design_gain: expected a number or (torque gain, force gain), got {gain!r}")
        torque, force = one(gain[0]), one(gain[1])
        return torque if torque == force else (torque, force)
    return one(gain)


def design_gain_vector(gain: DesignGain) -> FloatArray:
    """The per-axis scale ``[g_τ (3); g_F (3)]`` (6,) of a :func:`check_design_gain` gain."""
    g = check_design_gain(gain)
    torque, force = g if isinstance(g, tuple) else (g, g)
    return np.repeat([torque, force], 3).astype(np.float64)


def parse_design_gain(text: str) -> DesignGain:
    """``"2"`` or ``"1,10"`` (the command line's ``--design-gain``) as a :func:`check_design_gain` gain."""
    try:
        parts = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise ValueError(f"design_gain: expected G or G_TORQUE,G_FORCE, got {text!r}") from None
    return check_design_gain(parts[0] if len(parts) == 1 else parts)


def design_gain_label(gain: DesignGain) -> str:
    """``"x2"``, or ``"torque x1, force x10"`` for a pair."""
    g = check_design_gain(gain)
    return f"torque x{g[0]:g}, force x{g[1]:g}" if isinstance(g, tuple) else f"x{g:g}"


def check_residual_cost(cost: float, name: str = "residual_cost") -> float:
    """``cost`` as a finite float ≥ 0; ``ValueError`` naming ``name`` otherwise."""
    return check_nonnegative(cost, name)


def residual_cost_term(residual: ArrayLike, cost: float) -> float:
    """``−c · mean(clip(r, −1, 1)²)``: the L2 shaping of the policy's residual ``r`` (6,) per step
    (at most ``c`` per step, so at most ``c · steps`` an episode, against the env's reward of
    about the decades of error removed)."""
    r = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return -float(cost) * float(np.mean(r * r))


#: The env's observation entries ``log10(1 + λ_i)/10`` of the scaled information matrix's eigenvalues
#: (``FreeFlyerExcitation-v0``'s entries 14–23).
INFORMATION_FEATURES = slice(14, 24)


def information_gain_term(previous_obs: ArrayLike, obs: ArrayLike, weight: float) -> float:
    """``w · Δ log10 det(I + S RᵀR S)``: the dense information reward of one step, from the env's
    eigenvalue entries (:data:`INFORMATION_FEATURES`, each ``log10(1 + λ_i)/10``) before and after
    it.  Over an episode it sums to ``w`` times the decades of the final scaled information's
    determinant (the env refreshes the entries every ``solve_every`` steps)."""
    before = np.asarray(previous_obs, dtype=np.float64)[INFORMATION_FEATURES]
    after = np.asarray(obs, dtype=np.float64)[INFORMATION_FEATURES]
    return float(weight) * 10.0 * float(np.sum(after) - np.sum(before))


def check_hold_frequency(wn: float) -> float:
    """``wn`` as a float ≥ 0 [rad/s] (0: no hold); ``ValueError`` naming ``hold_natural_frequency``."""
    return check_nonnegative(wn, "hold_natural_frequency", "rad/s")


def hold_wrench(
    obs: ArrayLike,
    reference_p_I: ArrayLike,
    mass: float,
    inertia: float,
    natural_frequency: float,
    angular_speed_threshold: float,
) -> FloatArray:
    """A fixed closed-loop hold ``[τ; F]`` (body frame) from the measured pose and twist of ``obs``.

    * ``F_B = −m₀ (ω_n² R_IBᵀ (p_I − p_ref) + 2 ω_n v_B)``: a critically damped position hold at
      the natural frequency ``ω_n`` (from rest a drift of speed v₀ peaks at ``v₀ / (e ω_n)``);
    * ``τ_B = −J₀ · (|ω| − ω₀)/1 s · ω/|ω|`` for ``|ω| > ω₀`` (``angular_speed_threshold``), else 0:
      damping of the spin above ω₀ with a 1 s time constant, ``J₀ = tr J₀/3``.
    """
    o = np.asarray(obs, dtype=np.float64)
    p = o[0:3] - np.asarray(reference_p_I, dtype=np.float64)
    R = quat_to_rotation_matrix(o[3:7])
    w, v = o[7:10], o[10:13]
    force = -mass * (natural_frequency * natural_frequency * (R.T @ p) + 2.0 * natural_frequency * v)
    speed = float(np.linalg.norm(w))
    excess = speed - angular_speed_threshold
    torque = -inertia * excess * w / speed if excess > 0.0 else np.zeros(3)
    return np.concatenate([torque, force])


class HoldTerm:
    """The hold of one episode in residual units: ``hold_wrench(...) / (s · limits)`` (see
    :func:`hold_wrench`, spin threshold ω₀ = the env's ``max_angular_speed``); built at reset from
    the env's public properties."""

    def __init__(self, env: Any, natural_frequency: float, residual_scale: float) -> None:
        nom = env.nominal
        self.reference_p_I = env.reference[:3]
        self.mass = float(nom.mass)
        self.inertia = float(np.trace(nom.inertia_B)) / 3.0
        self.natural_frequency = natural_frequency
        # the env penalises the spin above max_angular_speed only: damping below it would remove
        # rotational excitation (inertia information) without reducing any penalty
        self.threshold = float(env.max_angular_speed)
        self.unit = residual_scale * np.asarray(env.actuators.limits, dtype=np.float64)

    def __call__(self, obs: ArrayLike) -> FloatArray:
        w = hold_wrench(
            obs, self.reference_p_I, self.mass, self.inertia, self.natural_frequency, self.threshold
        )
        return w / self.unit


# ---------------------------------------------------------------------------- the design
class InformationOptimalDesigns:
    """The information-optimal multisine of a nominal robot, by preset name (the shipped cache,
    ``agents/policies/information_optimal.json``); a custom nominal is optimised on first use
    (2 starts, 40 iterations: about a minute) and kept.

    ``gain`` g ≥ 1 scales every amplitude: the action ``clip(g A sin(2π f t + φ), −1, 1)`` keeps
    the design's frequencies and phases and spends more time near the limits (a square wave as
    g grows; see docs/sweeps.md#the-saturation-margin-and-the-louder-designs).  A pair
    ``(g_τ, g_F)`` scales the torques' and the forces' amplitudes separately.  g = 1 returns the
    cached design itself."""

    def __init__(self, cache: dict[str, Multisine] | None = None, gain: DesignGain = 1.0) -> None:
        self._cache = dict(load_information_optimal() if cache is None else cache)
        self.gain = check_design_gain(gain)
        self._scaled: dict[str, Multisine] = {}

    def __call__(self, name: str, nominal: InertialParameters) -> Multisine:
        if name not in self._cache:
            self._cache[name] = information_optimal_multisine(nominal, n_starts=2, maxiter=40)[0]
        if self.gain == 1.0:
            return self._cache[name]
        if name not in self._scaled:
            d = self._cache[name]
            self._scaled[name] = Multisine(
                design_gain_vector(self.gain) * d.amplitudes,
                d.frequencies_hz,
                d.phases_rad,
                f"{d.name} {design_gain_label(self.gain)}",
            )
        return self._scaled[name]

    def for_env(self, env: Any) -> Multisine:
        """The design of the episode's nominal robot of a reset ``FreeFlyerExcitation-v0``."""
        return self(env.nominal_name, env.nominal)


def _excitation_env(env: gym.Env) -> Any:
    base = env.unwrapped
    if not all(hasattr(base, a) for a in ("nominal", "nominal_name", "time")):
        raise ValueError(
            f"env: expected a FreeFlyerExcitation-v0 env (with nominal, nominal_name, time), got {base!r}"
        )
    return base


class ResidualExcitationWrapper(gym.ActionWrapper):
    """``FreeFlyerExcitation-v0`` driven by ``residual_action(design(t), action, residual_scale)``.

    The design is the information-optimal multisine of the episode's nominal robot, chosen at every
    reset; the action space is ``Box(−1, 1, (6,), float32)`` (the residual); with
    ``observe_design=True`` (default) the observation gains :data:`RESIDUAL_EXTRA_LABELS`.
    ``info["design_action"]`` is the design's action of the step and ``info["residual_action"]``
    the residual actually added (after the clips).  ``observe_clock=True`` appends
    :data:`CLOCK_LABELS` (:func:`clock_features`) after the design entries.
    ``gain_range`` makes it a gain policy (:func:`gain_action`); ``tempo_range`` as well gives that
    policy two more actions, the rates of the design's phase time on the torques and the forces
    (:func:`tempo_rates`): the action space is then ``Box(−1, 1, (8,))``.
    ``saturation_margin_sigmas`` k > 0 bounds the design plus residual by
    :func:`saturation_bound` (k actuation-noise stds inside the limits).  ``box_barrier=True``
    passes the applied action through :func:`agents.barrier.box_barrier_action` (zero in the box's interior);
    ``residual_cost`` c > 0 adds ``info["reward_residual"]`` = :func:`residual_cost_term` and
    ``information_weight`` w > 0 adds ``info["reward_information"]`` =
    :func:`information_gain_term` to the reward (training-only shaping: the env's own reward
    terms are unchanged)."""

    def __init__(
        self,
        env: gym.Env,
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
        self._base_env = _excitation_env(env)
        self.gain_range = None if gain_range is None else check_gain_range(gain_range)
        self.tempo_range = None if tempo_range is None else check_tempo_range(tempo_range)
        if self.tempo_range is not None and self.gain_range is None:
            raise ValueError("tempo_range: a tempo action is part of a gain policy (set gain_range too)")
        self._tau = np.zeros(6)  # the design's phase time per axis [s] (the tempo policy's)
        if self.gain_range is not None and hold_natural_frequency:
            raise ValueError("gain_range: a gain policy has no hold (hold_natural_frequency must be 0)")
        self.saturation_margin_sigmas = check_nonnegative(
            saturation_margin_sigmas, "saturation_margin_sigmas"
        )
        self._bound: FloatArray | None = None
        self.observe_clock = bool(observe_clock)
        if self.observe_clock and not observe_design:
            raise ValueError("observe_clock: the clock observation needs observe_design=True")
        self.box_barrier = bool(box_barrier)
        self.residual_cost = check_residual_cost(residual_cost)
        self.information_weight = check_residual_cost(information_weight, "information_weight")
        self._barrier: BarrierConstants | None = None
        self.residual_scale = check_residual_scale(residual_scale)
        self.hold_natural_frequency = check_hold_frequency(hold_natural_frequency)
        if self.hold_natural_frequency > 0.0 and self.residual_scale == 0.0:
            raise ValueError("hold_natural_frequency: a hold needs residual_scale > 0")
        self._hold: HoldTerm | None = None
        self._last_obs: FloatArray | None = None
        self.observe_design = bool(observe_design)
        self.designs = designs if designs is not None else InformationOptimalDesigns(gain=design_gain)
        if self.designs.gain != check_design_gain(design_gain):
            raise ValueError(f"design_gain: {design_gain} differs from the designs' gain {self.designs.gain}")
        n_act = 6 if self.tempo_range is None else 8
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        if self.observe_design:
            n = env.observation_space.shape[0] + len(RESIDUAL_EXTRA_LABELS)
            n += len(CLOCK_LABELS) if self.observe_clock else 0
            self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self._design: Multisine | None = None
        self._base_action = np.zeros(6, dtype=np.float32)
        self._nominal_features = np.zeros(2)

    @property
    def design(self) -> Multisine | None:
        """The episode's design (None before the first reset)."""
        return self._design

    def _observation(self, obs: FloatArray) -> FloatArray:
        if not self.observe_design:
            return obs
        o = residual_observation(obs, self._base_action, self._nominal_features)
        if not self.observe_clock:
            return o
        d = self._design
        tau = None if self.tempo_range is None else self._tau
        clk = clock_features(2.0 * np.pi * d.frequencies_hz, d.phases_rad, self._base_env.time, tau)
        return np.concatenate([o, clk])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        if self.hold_natural_frequency > 0.0:
            self._hold = HoldTerm(self._base_env, self.hold_natural_frequency, self.residual_scale)
        if self.box_barrier:
            self._barrier = BarrierConstants.from_env(self._base_env, self.saturation_margin_sigmas)
        self._design = self.designs.for_env(self._base_env)
        self._nominal_features = nominal_scale_features(self._base_env.nominal)
        if self.saturation_margin_sigmas > 0.0:
            act = self._base_env.actuators
            self._bound = saturation_bound(act.limits, act.noise_std, self.saturation_margin_sigmas)
        self._tau = np.full(6, float(self._base_env.time))
        self._base_action = self._design.action(self._base_env.time)
        return self._observation(obs), info

    def action(self, action: ArrayLike) -> FloatArray:
        if self._design is None:
            raise gym.error.ResetNeeded("step: call reset() before the first step of the env")
        if self._hold is not None:
            action = np.asarray(action, dtype=np.float64) + self._hold(self._last_obs)
        if self.tempo_range is not None:
            a = gain_action(self._base_action, self._tempo_split(action)[0], self.gain_range, self._bound)
        elif self.gain_range is not None:
            a = gain_action(self._base_action, action, self.gain_range, self._bound)
        else:
            a = residual_action(self._base_action, action, self.residual_scale, self._bound)
        if self._barrier is not None:
            a = box_barrier_action(a, self._last_obs, self._barrier)
        return a

    def step(self, action: ArrayLike):
        a = self.action(action)
        base = self._base_action
        obs, reward, terminated, truncated, info = self.env.step(a)
        if self.residual_cost > 0.0:
            info["reward_residual"] = residual_cost_term(action, self.residual_cost)
            reward = float(reward) + info["reward_residual"]
        if self.information_weight > 0.0:
            info["reward_information"] = information_gain_term(self._last_obs, obs, self.information_weight)
            reward = float(reward) + info["reward_information"]
        self._last_obs = obs
        info["design_action"] = base
        info["residual_action"] = a - base
        if self.tempo_range is None:
            self._base_action = self._design.action(self._base_env.time)
        else:  # the phase time advanced at the step's rates
            rates = tempo_rates(self._tempo_split(action)[1], self.tempo_range)
            self._tau = self._tau + rates * float(self._base_env.control_dt)
            self._base_action = self._design.action(self._tau)
        return self._observation(obs), reward, terminated, truncated, info

    def _tempo_split(self, action: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The tempo policy's action (8,) as its gain part (6,) and its tempo part (2,)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (8,):
            raise ValueError(f"action: expected shape (8,) (6 gains, 2 tempos), got {a.shape}")
        return a[:6], a[6:]


# ---------------------------------------------------------------------------- training
def make_residual_vec_env(
    n_envs: int,
    seed: int,
    env_kwargs: dict[str, Any],
    residual_scale: float = DEFAULT_RESIDUAL_SCALE,
    vec: str = "dummy",
    hold_natural_frequency: float = 0.0,
    box_barrier: bool = False,
    residual_cost: float = 0.0,
    information_weight: float = 0.0,
    observe_clock: bool = False,
    saturation_margin_sigmas: float = 0.0,
    design_gain: DesignGain = 1.0,
    gain_range: tuple[float, float] | None = None,
    tempo_range: tuple[float, float] | None = None,
):
    """An SB3 vector env of wrapped ``FreeFlyerExcitation-v0`` (each in ``Monitor``, then
    :class:`ResidualExcitationWrapper`), env i seeded with ``seed + i`` at its first reset."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

    if vec not in ("dummy", "subproc"):
        raise ValueError(f"vec: expected 'dummy' or 'subproc' for a residual policy, got {vec!r}")
    return sb3_make_vec_env(
        FreeFlyerExcitationEnv,
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        vec_env_cls=SubprocVecEnv if vec == "subproc" else DummyVecEnv,
        monitor_kwargs={"info_keywords": ("error",)},
        wrapper_class=ResidualExcitationWrapper,
        wrapper_kwargs={
            "residual_scale": residual_scale,
            "hold_natural_frequency": hold_natural_frequency,
            "box_barrier": box_barrier,
            "residual_cost": residual_cost,
            "information_weight": information_weight,
            "observe_clock": observe_clock,
            "saturation_margin_sigmas": saturation_margin_sigmas,
            "design_gain": design_gain,
            "gain_range": gain_range,
            "tempo_range": tempo_range,
        },
    )


def train_residual(
    out_dir: str | Path,
    timesteps: int = 1_200_000,
    seed: int = 0,
    n_envs: int = 8,
    vec: str = "native",
    env_kwargs: dict[str, Any] | None = None,
    ppo_kwargs: dict[str, Any] | None = None,
    net_arch: list[int] | None = None,
    residual_scale: float = DEFAULT_RESIDUAL_SCALE,
    hold_natural_frequency: float = 0.0,
    box_barrier: bool = False,
    residual_cost: float = 0.0,
    information_weight: float = 0.0,
    progress_every: int = 10_000,
    torch_threads: int = 1,
    log_std_init: float | None = None,
    log_std_final: float | None = None,
    argv: list[str] | None = None,
    observe_clock: bool = False,
    saturation_margin_sigmas: float = 0.0,
    design_gain: DesignGain = 1.0,
    gain_range: tuple[float, float] | None = None,
    action_repeat: int = 1,
    tempo_range: tuple[float, float] | None = None,
    common_noise_groups: int = 1,
):
    """PPO on :class:`ResidualExcitationWrapper`: :func:`agents.train.train` with the wrapped envs;
    writes what it writes (``policy.zip``, ``config.json`` with a ``"residual"`` entry,
    ``progress.csv``, the curve).

    The PPO defaults are :data:`agents.train.DEFAULT_PPO` / ``DEFAULT_NET_ARCH`` /
    ``DEFAULT_LOG_STD_INIT``.  Returns the model."""
    from agents import train as base
    from agents.residual_vector import make_residual_venv

    scale = check_residual_scale(residual_scale)
    hold = check_hold_frequency(hold_natural_frequency)
    cost = check_residual_cost(residual_cost)
    info_w = check_residual_cost(information_weight, "information_weight")
    barrier = bool(box_barrier)
    margin = check_nonnegative(saturation_margin_sigmas, "saturation_margin_sigmas")
    gain = check_design_gain(design_gain)
    gains = None if gain_range is None else check_gain_range(gain_range)
    tempos = None if tempo_range is None else check_tempo_range(tempo_range)
    if tempos is not None and gains is None:
        raise ValueError("tempo_range: a tempo action is part of a gain policy (set gain_range too)")
    residual = {
        "design": "information-optimal multisine (agents/policies/information_optimal.json)",
        "design_gain": gain,
        "gain_range": None if gains is None else list(gains),
        "tempo_range": None if tempos is None else list(tempos),
        "action_repeat": int(action_repeat),
        "common_noise_groups": int(common_noise_groups),
        "residual_scale": scale,
        "hold_natural_frequency": hold,
        "box_barrier": barrier,
        "residual_cost": cost,
        "information_weight": info_w,
        "observe_design": True,
        "observe_clock": bool(observe_clock),
        "saturation_margin_sigmas": margin,
        "extra_observation": list(RESIDUAL_EXTRA_LABELS) + (list(CLOCK_LABELS) if observe_clock else []),
    }
    return base.train(
        out_dir,
        timesteps=timesteps,
        seed=seed,
        n_envs=n_envs,
        vec=vec,
        env_kwargs=env_kwargs,
        ppo_kwargs=ppo_kwargs,
        net_arch=net_arch,
        progress_every=progress_every,
        torch_threads=torch_threads,
        log_std_init=base.DEFAULT_LOG_STD_INIT if log_std_init is None else log_std_init,
        log_std_final=log_std_final,
        argv=argv,
        make_venv=lambda n, s, kwargs, v: make_residual_venv(
            n,
            s,
            kwargs,
            scale,
            v,
            hold,
            barrier,
            cost,
            info_w,
            bool(observe_clock),
            margin,
            gain,
            gains,
            int(action_repeat),
            tempos,
            int(common_noise_groups),
        ),
        extra_config={"residual": residual},
        command="python -m agents.residual",
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.residual``: the options of ``freeflyer-train-excitation`` plus
    ``--residual-scale``."""
    from agents import train as base

    args_list = sys.argv[1:] if argv is None else list(argv)
    p = base.build_parser()
    p.prog = "python -m agents.residual"
    p.description = "Train a residual PPO policy on top of the information-optimal multisine."
    p.add_argument(
        "--residual-scale",
        type=float,
        default=DEFAULT_RESIDUAL_SCALE,
        help=f"largest correction per normalised axis, in [0, 1] (default {DEFAULT_RESIDUAL_SCALE})",
    )
    p.add_argument(
        "--hold-natural-frequency",
        type=float,
        default=0.0,
        help="natural frequency [rad/s] of a fixed position hold added to the residual (default 0: none)",
    )
    p.add_argument(
        "--box-barrier",
        action="store_true",
        help="pass the applied action through the box barrier of agents.barrier (zero inside the box)",
    )
    p.add_argument(
        "--residual-cost",
        type=float,
        default=0.0,
        help="weight c of the L2 shaping -c·mean(r²) per step on the residual (default 0: none)",
    )
    p.add_argument(
        "--information-weight",
        type=float,
        default=0.0,
        help="weight w of the dense reward w·Δlog10 det(I + S RᵀR S) per step (default 0: none)",
    )
    p.add_argument(
        "--observe-clock",
        action="store_true",
        help="append the clock observation (the design's unit sinusoids and fixed clocks, CLOCK_LABELS)",
    )
    p.add_argument(
        "--saturation-margin",
        type=float,
        default=0.0,
        help="keep the design plus residual this many actuation-noise stds inside the limits (default 0)",
    )
    p.add_argument(
        "--design-gain",
        default="1",
        help="scale of the design's amplitudes, >= 1 (clipped at the limits; default 1: the design), "
        "or G_TORQUE,G_FORCE for the torques and the forces separately",
    )
    p.add_argument(
        "--gain-range",
        default=None,
        help="G_LO,G_HI: the action is a per-axis gain on the design in this range (log-uniform) "
        "instead of a residual (default: a residual)",
    )
    p.add_argument(
        "--tempo-range",
        default=None,
        help="K_LO,K_HI: with --gain-range, two more actions: the rates of the design's phase time on "
        "the torques and the forces in this range (log-uniform; default: the design's tempo)",
    )
    p.add_argument(
        "--action-repeat",
        type=int,
        default=1,
        help="hold each action for this many env steps (native vector env only; default 1)",
    )
    try:  # agents.train's parser may gain the same option: then it is already there
        p.add_argument(
            "--log-std-init",
            type=float,
            default=None,
            help="initial log std of the Gaussian residual (default: agents.train's)",
        )
    except argparse.ArgumentError:
        pass
    p.add_argument(
        "--common-noise-groups",
        type=int,
        default=1,
        help="G >= 2: groups of G training envs share each episode's robot and noise, rewards minus "
        "the group's leave-one-out mean (needs --action-repeat = the episode; default 1: off)",
    )
    p.add_argument(
        "--log-std-final",
        type=float,
        default=None,
        help="anneal the exploration: the log std goes linearly from --log-std-init to this over the "
        "run and is not learned (default: learned, from --log-std-init)",
    )
    args = p.parse_args(args_list)
    try:
        env_kwargs = json.loads(args.env_kwargs)
        ppo_kwargs = json.loads(args.ppo_kwargs)
        net_arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
        if not isinstance(env_kwargs, dict) or not isinstance(ppo_kwargs, dict):
            raise ValueError("--env-kwargs/--ppo-kwargs must be JSON objects")
        train_residual(
            args.out,
            timesteps=args.timesteps,
            seed=args.seed,
            n_envs=args.n_envs,
            vec=args.vec,
            env_kwargs=env_kwargs,
            ppo_kwargs=ppo_kwargs,
            net_arch=net_arch,
            residual_scale=args.residual_scale,
            hold_natural_frequency=args.hold_natural_frequency,
            box_barrier=args.box_barrier,
            residual_cost=args.residual_cost,
            information_weight=args.information_weight,
            progress_every=args.progress_every,
            log_std_init=args.log_std_init,
            log_std_final=args.log_std_final,
            argv=args_list,
            observe_clock=args.observe_clock,
            saturation_margin_sigmas=args.saturation_margin,
            design_gain=parse_design_gain(args.design_gain),
            gain_range=None if args.gain_range is None else [float(x) for x in args.gain_range.split(",")],
            action_repeat=args.action_repeat,
            tempo_range=None if args.tempo_range is None else [float(x) for x in args.tempo_range.split(",")],
            common_noise_groups=args.common_noise_groups,
        )
    except (json.JSONDecodeError, ValueError) as exc:
        print(f"agents.residual: {exc}", file=sys.stderr)
        return 2
    print(f"saved {Path(args.out) / 'policy.zip'} and config.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
