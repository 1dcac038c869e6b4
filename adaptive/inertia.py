"""Inertial parameters of a rigid body about its reference point B.

The ten parameters (ESTIMATOR_SPEC §1) are ``π = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m rx, m ry, m rz, m]``
with ``J_B`` the rotational inertia about B in body axes (matrix entries, ``Jxy = −∫xy dm``),
``r = C − B`` the centre-of-mass offset in body coordinates [m] and ``m`` the mass [kg].

``π`` is linear in the mass distribution, so two bodies rigidly joined (both described about the
same point B in the same axes) have ``π_total = π_1 + π_2``: :func:`attach_payload` and
:func:`detach_payload` use exactly that.  Physical consistency is the positive definiteness of the
pseudo-inertia ``P(π) = ∫ [ρ;1][ρ;1]ᵀ dm`` (Wensing et al. 2017).
"""

from __future__ import annotations

from collections.abc import Mapping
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
    "pseudo_inertia",
]

#: Default margin ε of the consistency test ``P(π) ⪰ ε I`` (units of π), ESTIMATOR_SPEC §6.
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


def pseudo_inertia(pi: ArrayLike) -> FloatArray:
    """Pseudo-inertia ``P(π) = [[½ tr(J_B) I − J_B, m r], [m rᵀ, m]]`` (4×4, linear in π)."""
    pi = _vector(pi, 10, "pi")
    J = inertia_from_vector6(pi[:6])
    P = np.empty((4, 4))
    P[:3, :3] = 0.5 * np.trace(J) * np.eye(3) - J
    P[:3, 3] = pi[6:9]
    P[3, :3] = pi[6:9]
    P[3, 3] = pi[9]
    return P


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
        return float(np.linalg.eigvalsh(self.pseudo_inertia())[0])

    def is_physically_consistent(self, eps: float = 0.0) -> bool:
        """True iff ``P(π) − eps I`` is positive definite (Cholesky test)."""
        try:
            np.linalg.cholesky(self.pseudo_inertia() - eps * np.eye(4))
        except np.linalg.LinAlgError:
            return False
        return True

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
    """Group errors of ESTIMATOR_SPEC §7: relative inertia (6 entries), CoM and mass errors.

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
