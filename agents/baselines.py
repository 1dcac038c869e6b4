"""Non-learned excitation baselines for ``FreeFlyerExcitation-v0`` (open-loop wrench signals).

Every baseline is a :class:`Multisine`: per axis ``a_i(t) = clip(A_i sin(2π f_i t + φ_i), −1, 1)``,
a *normalised* action (the env multiplies by ``[torque_limit; force_limit]``), so all baselines
respect the same actuator limits as the learned policy.

* :func:`zero_wrench` — A = 0 (the robot drifts on its small initial twist).
* :func:`random_multisine` — A_i ~ U(0.2, 1), f_i ~ U(0.05, 1) Hz, φ_i ~ U(0, 2π) from a seed.
* :func:`paper_sinusoids` — the seed paper's multisine (``adaptive.signals``,
  docs/experiments.md#excitation), frequencies and phases as printed, amplitudes *scaled to the
  limits*: the torque amplitudes
  (0.8, 1.0, 1.2) Nm multiplied by ``torque_limit / 1.2`` and the force amplitudes
  (1.5, 1.2, 1.0) N by ``force_limit / 1.5`` (the largest one of each group at the limit).
  ``body_scaled=True`` gives instead the paper's body-scaled amplitudes for the nominal robot
  (torques × tr J_B/6.5, forces × m/5), clipped at the limits.
* :func:`information_optimal_multisine` — amplitudes, frequencies and phases that maximise
  ``log det(S HᵀH S)`` of the Richardson-DQVI rows (``adaptive.regressors.dqvi4_regressor``,
  S the env's parameter scaling) of a noise-free simulation of the **nominal** robot from rest,
  minus ``penalty_weight ×`` the env's workspace and speed penalties, by L-BFGS-B
  (``scipy.optimize``, numerical gradients) from a few starts.  D-optimal design: with white
  wrench noise ``(HᵀH)⁻¹`` is the estimate's covariance.  The optimum for each preset is cached
  in ``agents/policies/information_optimal.json`` (``python -m agents.baselines`` recomputes it).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from adaptive.inertia import InertialParameters
from adaptive.regressors import dqvi4_regressor
from adaptive.robots import PRESETS
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval
from freeflyer_env.state import IDX_OMEGA, IDX_P, STATE_DIM, pose_from_state

FloatArray = NDArray[np.float64]

__all__ = [
    "INFO_OPTIMAL_CACHE",
    "Multisine",
    "information_objective",
    "information_optimal_multisine",
    "paper_sinusoids",
    "random_multisine",
    "zero_wrench",
]

INFO_OPTIMAL_CACHE = Path(__file__).parent / "policies" / "information_optimal.json"
#: Frequency bounds of the optimised multisine [Hz] (0.05 Hz: one period in 20 s; 1 Hz: 20 samples
#: per period).
FREQ_BOUNDS_HZ = (0.05, 1.0)
#: The env's termination thresholds (defaults of FreeFlyerExcitation-v0) [rad/s], [m].
LOST_ANGULAR_SPEED = 10.0
LOST_DISTANCE = 5.0


@dataclass(frozen=True)
class Multisine:
    """Normalised open-loop action ``clip(A sin(2π f t + φ), −1, 1)`` per axis (6 each)."""

    amplitudes: FloatArray
    frequencies_hz: FloatArray
    phases_rad: FloatArray
    name: str = "multisine"

    def action(self, t: float) -> FloatArray:
        a = self.amplitudes * np.sin(2.0 * np.pi * self.frequencies_hz * t + self.phases_rad)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def actions(self, n: int, dt: float) -> FloatArray:
        """Actions at ``t_k = k dt``, k < n → (n, 6)."""
        t = np.arange(n)[:, None] * dt
        a = self.amplitudes * np.sin(2.0 * np.pi * self.frequencies_hz * t + self.phases_rad)
        return np.clip(a, -1.0, 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "amplitudes": self.amplitudes.tolist(),
            "frequencies_hz": self.frequencies_hz.tolist(),
            "phases_rad": self.phases_rad.tolist(),
        }


def _limits(torque_limit: float, force_limit: float) -> FloatArray:
    return np.array([torque_limit] * 3 + [force_limit] * 3, dtype=float)


def zero_wrench() -> Multisine:
    z = np.zeros(6)
    return Multisine(z, z.copy(), z.copy(), "zero wrench")


def random_multisine(seed: int) -> Multisine:
    rng = np.random.default_rng(seed)
    return Multisine(
        rng.uniform(0.2, 1.0, 6),
        rng.uniform(*FREQ_BOUNDS_HZ, 6),
        rng.uniform(0.0, 2 * np.pi, 6),
        "random multisine",
    )


def paper_sinusoids(
    torque_limit: float = 2.0,
    force_limit: float = 3.0,
    body_scaled: bool = False,
    nominal: InertialParameters | None = None,
) -> Multisine:
    """The paper's multisine as a normalised action (see the module docstring for the two scalings)."""
    amp = PAPER_AMPLITUDES.copy()
    if body_scaled:
        if nominal is None:
            raise ValueError("nominal: body_scaled paper sinusoids need the nominal robot")
        amp[:3] *= np.trace(nominal.inertia_B) / 6.5
        amp[3:] *= nominal.mass / 5.0
        a = np.minimum(amp / _limits(torque_limit, force_limit), 1.0)
        name = "paper sinusoids (body-scaled)"
    else:
        a = np.concatenate([amp[:3] / amp[:3].max(), amp[3:] / amp[3:].max()])
        name = "paper sinusoids (scaled to limits)"
    return Multisine(a, PAPER_FREQUENCIES_HZ.copy(), PAPER_PHASES_RAD.copy(), name)


# ---------------------------------------------------------------------------- D-optimal design
def information_objective(
    x: FloatArray,
    nominal: InertialParameters,
    n_steps: int = 400,
    dt: float = 0.05,
    torque_limit: float = 2.0,
    force_limit: float = 3.0,
    workspace_half_width: float = 1.0,
    max_angular_speed: float = 2.0,
    max_linear_speed: float = 0.5,
    penalty_weight: float = 10.0,
) -> float:
    """``−log det(S HᵀH S) + penalty_weight · (workspace + speed penalties of the env)`` for the
    multisine ``x = [A (6), f (6) Hz, φ (6)]`` on the noise-free nominal robot from rest at the
    origin (to be minimised)."""
    ms = Multisine(x[:6], x[6:12], x[12:18])
    actions = ms.actions(n_steps, dt)
    W = actions * _limits(torque_limit, force_limit)
    model = RigidBodyModel.from_params(nominal)
    X = np.empty((n_steps + 1, STATE_DIM))
    X[0] = initial_state()
    for k in range(n_steps):
        X[k + 1] = integrate_interval(X[k], model, W[k], dt)
        s = X[k + 1]
        # the env would terminate here (lost / tumbling): stop (a spinning body is also slow to
        # integrate); the sooner, the worse
        w, p = s[IDX_OMEGA], s[IDX_P]
        if w @ w > LOST_ANGULAR_SPEED**2 or p @ p > LOST_DISTANCE**2:
            return 1e4 * (2.0 - k / n_steps)
    poses = pose_from_state(X)
    rows = dqvi4_regressor(poses, W, dt)
    tr = float(np.trace(nominal.inertia_B))
    scale = np.array([tr / 2.0] * 6 + [nominal.mass * 0.1] * 3 + [nominal.mass])
    H = rows.H.reshape(-1, 10) * scale
    sign, logdet = np.linalg.slogdet(H.T @ H)
    if sign <= 0:
        return 1e6
    out = np.maximum(np.abs(X[1:, 4:7]) - workspace_half_width, 0.0)
    d_out = np.sqrt((out * out).sum(axis=1)).sum()
    w = np.linalg.norm(X[1:, 7:10], axis=1)
    v = np.linalg.norm(X[1:, 10:13], axis=1)
    over = (np.maximum(w - max_angular_speed, 0.0) / max_angular_speed).sum() + (
        np.maximum(v - max_linear_speed, 0.0) / max_linear_speed
    ).sum()
    return float(-logdet + penalty_weight * (d_out + over))


def information_optimal_multisine(
    nominal: InertialParameters,
    n_starts: int = 4,
    seed: int = 0,
    maxiter: int = 60,
    name: str = "information-optimal multisine",
    **objective_kwargs: Any,
) -> tuple[Multisine, dict[str, Any]]:
    """Optimise the multisine for ``nominal`` (L-BFGS-B from ``n_starts`` starts: the paper's
    frequencies and torque phases at half the paper's body-scaled amplitudes, force phases π/2, then
    random ones on that scale); returns it and a record of the run."""
    rng = np.random.default_rng(seed)
    bounds = [(0.0, 1.0)] * 6 + [FREQ_BOUNDS_HZ] * 6 + [(0.0, 2 * np.pi)] * 6
    # starts on the body's scale: half the paper's body-scaled amplitudes, then random ones
    # (per group at most that scale); otherwise a light body starts out tumbling
    lim = _limits(objective_kwargs.get("torque_limit", 2.0), objective_kwargs.get("force_limit", 3.0))
    body = PAPER_AMPLITUDES.copy()
    body[:3] *= np.trace(nominal.inertia_B) / 6.5
    body[3:] *= nominal.mass / 5.0
    body = np.minimum(body / lim, 1.0)
    # force phases π/2 (cosines): a force A cos(2πft) from rest gives a bounded, drift-free
    # displacement, so the starts stay in the box (with the paper's phases the body drifts away)
    drift_free = np.concatenate([PAPER_PHASES_RAD[:3], np.full(3, np.pi / 2)])
    starts = [np.concatenate([0.5 * body, PAPER_FREQUENCIES_HZ, drift_free])]
    for _ in range(n_starts - 1):
        phases = np.concatenate([rng.uniform(0, 2 * np.pi, 3), np.full(3, np.pi / 2)])
        starts.append(
            np.concatenate([body * rng.uniform(0.2, 0.8, 6), rng.uniform(*FREQ_BOUNDS_HZ, 6), phases])
        )
    best = None
    t0 = time.perf_counter()
    n_eval = 0
    for x0 in starts:
        res = (
            minimize(
                information_objective,
                x0,
                args=(nominal,),
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": maxiter, "eps": 1e-4},
            )
            if not objective_kwargs
            else minimize(
                lambda x: information_objective(x, nominal, **objective_kwargs),
                x0,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": maxiter, "eps": 1e-4},
            )
        )
        n_eval += int(res.nfev)
        if best is None or res.fun < best.fun:
            best = res
    assert best is not None
    x = best.x
    ms = Multisine(x[:6].copy(), x[6:12].copy(), x[12:18].copy(), name)
    record = {
        "objective": float(best.fun),
        "evaluations": n_eval,
        "seconds": round(time.perf_counter() - t0, 1),
        **ms.to_dict(),
    }
    return ms, record


def load_information_optimal(path: Path = INFO_OPTIMAL_CACHE) -> dict[str, Multisine]:
    """The cached optimum of every preset (empty if the cache is missing)."""
    if not path.exists():
        return {}
    data = json.loads(path.read_text())
    return {
        k: Multisine(
            np.array(v["amplitudes"]), np.array(v["frequencies_hz"]), np.array(v["phases_rad"]), v["name"]
        )
        for k, v in data["presets"].items()
    }


def main(argv: list[str] | None = None) -> int:
    """Recompute the cached information-optimal multisines (all presets, or ``--presets``); the
    cache file is rewritten after every preset (existing entries of other presets are kept)."""
    import argparse

    p = argparse.ArgumentParser(description="Optimise the information-optimal multisine of every preset.")
    p.add_argument("--out", default=str(INFO_OPTIMAL_CACHE))
    p.add_argument("--starts", type=int, default=2)
    p.add_argument("--maxiter", type=int, default=25)
    p.add_argument("--presets", default=",".join(PRESETS), help="comma-separated preset names")
    args = p.parse_args(argv)
    path = Path(args.out)
    out: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"presets": {}}
    settings = {
        "starts": args.starts,
        "maxiter": args.maxiter,
        "n_steps": 400,
        "dt": 0.05,
        "penalty_weight": 10.0,
    }
    for name in [n.strip() for n in args.presets.split(",") if n.strip()]:
        if name not in PRESETS:
            raise SystemExit(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
        _ms, rec = information_optimal_multisine(PRESETS[name], n_starts=args.starts, maxiter=args.maxiter)
        out["presets"][name] = {**rec, "settings": settings}
        print(
            f"{name}: objective {rec['objective']:.3f} "
            f"({rec['evaluations']} evaluations, {rec['seconds']} s)",
            flush=True,
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
