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
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive import information
from adaptive.inertia import InertialParameters
from adaptive.information import FREQ_BOUNDS_HZ, Multisine
from adaptive.information import wrench_limits as _limits
from adaptive.robots import PRESETS
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval
from freeflyer_env.state import IDX_OMEGA, IDX_P, STATE_DIM

FloatArray = NDArray[np.float64]

__all__ = [
    "FREQ_BOUNDS_HZ",
    "INFO_OPTIMAL_CACHE",
    "Multisine",
    "env_rollout",
    "information_objective",
    "information_optimal_multisine",
    "paper_sinusoids",
    "random_multisine",
    "zero_wrench",
]

INFO_OPTIMAL_CACHE = Path(__file__).parent / "policies" / "information_optimal.json"
#: The env's termination thresholds (defaults of FreeFlyerExcitation-v0) [rad/s], [m].
LOST_ANGULAR_SPEED = 10.0
LOST_DISTANCE = 5.0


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
# The design lives in adaptive.information (the adaptive layer may not import agents); these thin
# wrappers give it the env's simulator and keep the old signatures.
def env_rollout(nominal: InertialParameters, wrenches: FloatArray, dt: float) -> FloatArray:
    """:data:`adaptive.information.Rollout` with the env's integrator: states (k + 1, 13) of the
    noise-free ``nominal`` body from rest at the origin, stopped after the first step that the
    env would terminate (angular speed above ``LOST_ANGULAR_SPEED`` or B farther than
    ``LOST_DISTANCE`` from the origin; a spinning body is also slow to integrate)."""
    model = RigidBodyModel.from_params(nominal)
    n_steps = len(wrenches)
    X = np.empty((n_steps + 1, STATE_DIM))
    X[0] = initial_state()
    for k in range(n_steps):
        X[k + 1] = integrate_interval(X[k], model, wrenches[k], dt)
        s = X[k + 1]
        w, p = s[IDX_OMEGA], s[IDX_P]
        if w @ w > LOST_ANGULAR_SPEED**2 or p @ p > LOST_DISTANCE**2:
            return X[: k + 2]
    return X


def information_objective(x: FloatArray, nominal: InertialParameters, *args: Any, **kwargs: Any) -> float:
    """:func:`adaptive.information.information_objective` on the env's simulator
    (:func:`env_rollout`); the other arguments as there."""
    return information.information_objective(x, nominal, env_rollout, *args, **kwargs)


def information_optimal_multisine(
    nominal: InertialParameters, *args: Any, **kwargs: Any
) -> tuple[Multisine, dict[str, Any]]:
    """:func:`adaptive.information.information_optimal_multisine` on the env's simulator
    (:func:`env_rollout`); the other arguments as there."""
    return information.information_optimal_multisine(nominal, env_rollout, *args, **kwargs)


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
