"""Inertial parameters of a rigid body about its reference point B.

The ten parameters (docs/conventions.md#parameter-vector) are
``π = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m rx, m ry, m rz, m]``
with ``J_B`` the rotational inertia about B in body axes (matrix entries, ``Jxy = −∫xy dm``),
``r = C − B`` the centre-of-mass offset in body coordinates [m] and ``m`` the mass [kg].

``π`` is linear in the mass distribution, so two bodies rigidly joined (both described about the
same point B in the same axes) have ``π_total = π_1 + π_2``: :func:`attach_payload` and
:func:`detach_payload` use exactly that.  Physical consistency is the positive definiteness of the
pseudo-inertia ``P(π) = ∫ [ρ;1][ρ;1]ᵀ dm`` (Wensing et al. 2017; docs/conventions.md#pseudo-inertia).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import skew

FloatArray = NDArray[np.float64]

__all__ = [
    "CONSISTENCY_EPS",
    "InertialParameters",
    "attach_payload",
    "box_inertia_C",
    "detach_payload",
    "group_errors",
    "inertia_from_vector6",
    "inertia_to_vector6",
    "is_pd_pseudo_inertia",
    "pseudo_inertia",
    "pseudo_inertia_basis",
    "pseudo_inertia_lambda_min",
]

#: Default margin ε of the consistency test ``P(π) ⪰ ε I`` (units of π), see docs/consistency.md#the-sdp.
CONSISTENCY_EPS = 1e-6


def _vector(value: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def inertia_to_vector6(inertia: ArrayLike) -> FloatArray:
    """``[Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]`` of a symmetric 3×3 inertia matrix (matrix entries)."""
    J = np.asarray(inertia, dtype=float)
    return np.array([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])


def inertia_from_vector6(j6: ArrayLike) -> FloatArray:
    """Symmetric 3×3 inertia matrix from ``[Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]``."""
    jxx, jyy, jzz, jxy, jxz, jyz = np.asarray(j6, dtype=float)
    return np.array([[jxx, jxy, jxz], [jxy, jyy, jyz], [jxz, jyz, jzz]])


def pseudo_inertia(pi: ArrayLike, *, check: bool = True) -> FloatArray:
    """Pseudo-inertia ``P(π) = [[½ tr(J_B) I − J_B, m r], [m rᵀ, m]]`` (4×4, linear in π).

    The one definition of P(π) in the package: the basis of :func:`pseudo_inertia_basis` and the
    SDP's svec form are derived from it.  ``check=False`` skips the validation of π (shape (10,),
    finite) for callers that hold an already validated float vector.
    """
    if check:
        pi = _vector(pi, 10, "pi")
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = pi.tolist() if isinstance(pi, np.ndarray) else pi
    half = 0.5 * (jxx + jyy + jzz)
    return np.array(
        [
            [half - jxx, -jxy, -jxz, hx],
            [-jxy, half - jyy, -jyz, hy],
            [-jxz, -jyz, half - jzz, hz],
            [hx, hy, hz, m],
        ]
    )


def pseudo_inertia_lambda_min(pi: ArrayLike, *, check: bool = True) -> float:
    """``λ_min(P(π))`` (LAPACK ``syevd`` through numpy); positive iff π is physically consistent.
    ``check`` as in :func:`pseudo_inertia`."""
    return float(np.linalg.eigvalsh(pseudo_inertia(pi, check=check))[0])


def pseudo_inertia_basis() -> FloatArray:
    """``E[i] = P(e_i)`` (10, 4, 4), so that ``P(π) = Σ_i π_i E[i]``: the linear map of
    :func:`pseudo_inertia` as data, for gradients ``∂(uᵀP(π)u)/∂π_i = uᵀE[i]u``.

    (Zeros are stored as +0.0, so that sums over the basis do not depend on signed zeros.)
    """
    return np.array([pseudo_inertia(e, check=False) for e in np.eye(10)]) + 0.0


def is_pd_pseudo_inertia(pi: Sequence[float], eps: float = 0.0) -> bool:
    """The consistency test: True iff ``P(π) − eps I`` is positive definite (strictly).

    ``eps = 0`` is physical consistency; the estimator and the SDP use the margin
    :data:`CONSISTENCY_EPS`.  The 4×4 Cholesky factorisation is written out in scalar arithmetic
    (several times cheaper than building P and calling LAPACK), for the estimator's per-update use:
    π is not validated; pass 10 floats, fastest as a list (``ndarray.tolist()``; numpy scalars
    work too, and then the answer is a ``numpy.bool_``).  Any NaN gives False.
    """
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = pi
    half_trace = 0.5 * (jxx + jyy + jzz)
    d0 = half_trace - jxx - eps
    if not d0 > 0.0:
        return False
    l00 = math.sqrt(d0)
    l10, l20, l30 = -jxy / l00, -jxz / l00, hx / l00
    d1 = half_trace - jyy - eps - l10 * l10
    if not d1 > 0.0:
        return False
    l11 = math.sqrt(d1)
    l21 = (-jyz - l20 * l10) / l11
    l31 = (hy - l30 * l10) / l11
    d2 = half_trace - jzz - eps - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False
    l32 = (hz - l30 * l20 - l31 * l21) / math.sqrt(d2)
    return m - eps - l30 * l30 - l31 * l31 - l32 * l32 > 0.0


@dataclass(frozen=True, eq=False)
class InertialParameters:
    """Mass [kg], CoM offset ``com_B = C − B`` [m] and inertia ``inertia_B`` about B [kg m²].

    Construction validates shapes and finiteness (``ValueError`` naming the field) but not
    physical consistency, because unconstrained estimates may be inconsistent: use
    :meth:`is_physically_consistent` or :meth:`require_consistent`.
    """

    mass: float
    com_B: FloatArray
    inertia_B: FloatArray

    def __post_init__(self) -> None:
        mass = float(np.asarray(self.mass, dtype=float))
        if not np.isfinite(mass):
            raise ValueError(f"mass: expected a finite number, got {self.mass!r}")
        com = _vector(self.com_B, 3, "com_B")
        J = np.asarray(self.inertia_B, dtype=float)
        if J.shape != (3, 3):
            raise ValueError(f"inertia_B: expected shape (3, 3), got {J.shape}")
        if not np.all(np.isfinite(J)):
            raise ValueError("inertia_B: contains non-finite values")
        if not np.allclose(J, J.T, rtol=1e-9, atol=1e-12):
            raise ValueError("inertia_B: expected a symmetric 3x3 matrix")
        J = 0.5 * (J + J.T)
        com.setflags(write=False)
        J.setflags(write=False)
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "com_B", com)
        object.__setattr__(self, "inertia_B", J)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_pi(cls, pi: ArrayLike) -> InertialParameters:
        """From ``π = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m rx, m ry, m rz, m]``; needs ``m ≠ 0``."""
        pi = _vector(pi, 10, "pi")
        if pi[9] == 0.0:
            raise ValueError("pi: mass pi[9] is zero, the CoM offset is undefined")
        return cls(pi[9], pi[6:9] / pi[9], inertia_from_vector6(pi[:6]))

    @classmethod
    def from_com_inertia(cls, mass: float, com_B: ArrayLike, inertia_C: ArrayLike) -> InertialParameters:
        """From the inertia ``inertia_C`` about the CoM (body axes), by the parallel-axis theorem
        ``J_B = J_C + m (|r|² I − r rᵀ)``."""
        com = _vector(com_B, 3, "com_B")
        J_C = np.asarray(inertia_C, dtype=float)
        if J_C.shape != (3, 3):
            raise ValueError(f"inertia_C: expected shape (3, 3), got {J_C.shape}")
        mass = float(mass)
        return cls(mass, com, J_C + mass * (com @ com * np.eye(3) - np.outer(com, com)))

    @classmethod
    def coerce(cls, value: Any, name: str = "robot") -> InertialParameters:
        """Accept an ``InertialParameters``, a mapping with ``mass``, ``com_B``, ``inertia_B``
        (``inertia_B`` a 3×3 matrix or the 6-vector ``[Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]``), or a π
        10-vector; raise ValueError naming ``name`` otherwise."""
        if isinstance(value, InertialParameters):
            return value
        if isinstance(value, Mapping):
            missing = {"mass", "com_B", "inertia_B"} - set(value)
            if missing:
                raise ValueError(f"{name}: mapping is missing keys {sorted(missing)}")
            J = np.asarray(value["inertia_B"], dtype=float)
            if J.shape == (6,):
                J = inertia_from_vector6(J)
            try:
                return cls(value["mass"], value["com_B"], J)
            except ValueError as exc:
                raise ValueError(f"{name}.{exc}") from None
        arr = np.asarray(value, dtype=float) if not isinstance(value, str) else None
        if arr is not None and arr.shape == (10,):
            return cls.from_pi(arr)
        raise ValueError(
            f"{name}: expected InertialParameters, a mapping with mass/com_B/inertia_B, "
            f"or a 10-vector pi, got {type(value).__name__}"
        )

    # ------------------------------------------------------------------ derived quantities
    @property
    def pi(self) -> FloatArray:
        """The parameter vector π (10,)."""
        return np.concatenate([inertia_to_vector6(self.inertia_B), self.mass * self.com_B, [self.mass]])

    @property
    def first_moment_B(self) -> FloatArray:
        """``c = m r`` [kg m]."""
        return self.mass * self.com_B

    @property
    def inertia_C(self) -> FloatArray:
        """Rotational inertia about the CoM, body axes: ``J_C = J_B − m (|r|² I − r rᵀ)``."""
        r = self.com_B
        return self.inertia_B - self.mass * (r @ r * np.eye(3) - np.outer(r, r))

    def spatial_inertia(self) -> FloatArray:
        """6×6 spatial inertia about B, ``M = [[J_B, m S(r)], [m S(r)ᵀ, m I]]`` ([ω; v] order)."""
        M = np.zeros((6, 6))
        mS = self.mass * skew(self.com_B)
        M[:3, :3] = self.inertia_B
        M[:3, 3:] = mS
        M[3:, :3] = mS.T
        M[3:, 3:] = self.mass * np.eye(3)
        return M

    def pseudo_inertia(self) -> FloatArray:
        """The 4×4 pseudo-inertia ``P(π)``."""
        return pseudo_inertia(self.pi)

    def min_pseudo_inertia_eigenvalue(self) -> float:
        """``λ_min(P(π))``; positive iff the parameters are physically consistent."""
        return pseudo_inertia_lambda_min(self.pi, check=False)

    def is_physically_consistent(self, eps: float = 0.0) -> bool:
        """True iff ``P(π) − eps I`` is positive definite (:func:`is_pd_pseudo_inertia`)."""
        return is_pd_pseudo_inertia(self.pi.tolist(), eps)

    def require_consistent(self, name: str = "parameters", eps: float = 0.0) -> None:
        """Raise ValueError unless physically consistent."""
        if not self.is_physically_consistent(eps):
            raise ValueError(
                f"{name}: not physically consistent (lambda_min of the pseudo-inertia = "
                f"{self.min_pseudo_inertia_eigenvalue():.3g} <= {eps:g}); check that the mass is "
                "positive and the inertia about the CoM satisfies the triangle inequalities"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly description (lists of floats)."""
        return {
            "mass": self.mass,
            "com_B": self.com_B.tolist(),
            "inertia_B": self.inertia_B.tolist(),
            "pi": self.pi.tolist(),
        }

    def __repr__(self) -> str:
        com = np.array2string(self.com_B, precision=4)
        j6 = np.array2string(inertia_to_vector6(self.inertia_B), precision=4)
        return f"InertialParameters(mass={self.mass:.6g}, com_B={com}, inertia_B(6)={j6})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InertialParameters):
            return NotImplemented
        return bool(np.array_equal(self.pi, other.pi))

    def __hash__(self) -> int:
        return hash(self.pi.tobytes())


def box_inertia_C(mass: float, size: ArrayLike) -> FloatArray:
    """Inertia about its centre of a solid cuboid of edge lengths ``size = (a, b, c)`` [m]."""
    a, b, c = _vector(size, 3, "size")
    return (mass / 12.0) * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def attach_payload(body: InertialParameters, payload: InertialParameters) -> InertialParameters:
    """Rigidly attach ``payload`` (described about the body's B, in body axes) to ``body``.

    Returns the composite parameters ``π_body + π_payload``; raises ValueError if either input or
    the result is not physically consistent.
    """
    body.require_consistent("body")
    payload.require_consistent("payload")
    out = InertialParameters.from_pi(body.pi + payload.pi)
    out.require_consistent("composite")
    return out


def detach_payload(composite: InertialParameters, payload: InertialParameters) -> InertialParameters:
    """Remove ``payload`` from ``composite`` (``π_composite − π_payload``); ValueError if the
    remainder is not physically consistent (the payload was not part of the composite)."""
    payload.require_consistent("payload")
    remaining = composite.pi - payload.pi
    if remaining[9] <= 0.0:
        raise ValueError(
            f"payload: mass {payload.mass:g} kg is not less than the composite's {composite.mass:g} kg"
        )
    out = InertialParameters.from_pi(remaining)
    out.require_consistent("body after release")
    return out


def group_errors(estimate: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """Group errors (docs/experiments.md#error-metrics): relative inertia (6 entries), CoM and mass errors.

    The CoM error is relative to ``|r|`` and absolute (in metres) when the true ``r`` is zero.
    """
    j_est = inertia_to_vector6(estimate.inertia_B)
    j_true = inertia_to_vector6(truth.inertia_B)
    r_norm = float(np.linalg.norm(truth.com_B))
    com_err = float(np.linalg.norm(estimate.com_B - truth.com_B))
    return {
        "inertia": float(np.linalg.norm(j_est - j_true) / np.linalg.norm(j_true)),
        "com": com_err / r_norm if r_norm > 0.0 else com_err,
        "mass": abs(estimate.mass - truth.mass) / abs(truth.mass),
    }
