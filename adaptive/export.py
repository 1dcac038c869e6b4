"""Export an estimate for simulators and controllers: a YAML summary and a URDF ``<inertial>`` block
(docs/contracts.md#freeflyer-estimate).

YAML (written by hand, no dependency): the log's name, the status, mass, CoM offset ``com_B``
(``C − B``, body axes), the inertia about the CoM and about B (body axes), π, and — when the
estimate is this step's fit from data — standard errors: π's (:attr:`EstimateResult.standard_errors`)
and, by the delta method, those of the mass, the CoM and the inertia about the CoM
(:func:`delta_method`).  Their scope is that of π's (docs/estimation.md#standard-errors): wrench
noise in a fit that is not bias-limited; they are the least-squares fit's, also when the returned
estimate is the consistent projection.

URDF: ``<inertial>`` with ``origin xyz`` = the CoM and the inertia about the CoM, as URDF expects
(``ixx … izz`` are the matrix entries, body axes, about the CoM).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from adaptive.inertia import InertialParameters, inertia_to_vector6
from adaptive.results import EstimateResult

FloatArray = NDArray[np.float64]

__all__ = [
    "EXPORT_SUFFIXES",
    "SE_SCOPE",
    "com_inertia_jacobian",
    "delta_method",
    "export_estimate",
    "pi_covariance",
    "to_urdf",
    "to_yaml",
]

#: File suffixes of :func:`export_estimate`: YAML and URDF.
EXPORT_SUFFIXES = (".yaml", ".yml", ".urdf")
#: The caveat written next to the standard errors.
SE_SCOPE = (
    "least-squares standard errors for wrench noise (docs/estimation.md#standard-errors); not "
    "calibrated for pose noise, smoothed poses or bias-limited fits"
)
_J6_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def pi_covariance(result: EstimateResult) -> FloatArray | None:
    """The covariance (10, 10) of the fit's π, ``c² σ̂² R⁻¹ R⁻ᵀ`` (the matrix whose diagonal's root
    is :attr:`EstimateResult.standard_errors`); None without a fit from data."""
    if not result.from_data or result.R is None or result.n_rows <= 10:
        return None
    R_inv, info = lapack.dtrtri(result.R, lower=0)
    if info != 0:
        return None
    sigma2 = result.noise_inflation**2 * result.rss / (result.n_rows - 10)
    return sigma2 * (R_inv @ R_inv.T)


def com_inertia_jacobian(pi: ArrayLike) -> FloatArray:
    """Jacobian (10, 10) of ``[J_C6, r, m]`` with respect to π = ``[J_B6, h, m]`` (``h = m r``).

    ``r = h / m`` and ``J_C6 = J_B6 − g(h) / m`` with ``g(h) = vec6(|h|² I − h hᵀ)``, the
    parallel-axis term (docs/conventions.md#parameter-vector); ``vec6`` orders
    ``[xx, yy, zz, xy, xz, yz]``."""
    p = np.asarray(pi, dtype=float)
    if p.shape != (10,) or not np.isfinite(p).all() or p[9] == 0.0:
        raise ValueError(f"pi: expected a finite 10-vector with a non-zero mass pi[9], got {pi!r}")
    h, m = p[6:9], p[9]
    hx, hy, hz = h
    g = np.array([hy * hy + hz * hz, hx * hx + hz * hz, hx * hx + hy * hy, -hx * hy, -hx * hz, -hy * hz])
    dg = np.array(
        [
            [0.0, 2 * hy, 2 * hz],
            [2 * hx, 0.0, 2 * hz],
            [2 * hx, 2 * hy, 0.0],
            [-hy, -hx, 0.0],
            [-hz, 0.0, -hx],
            [0.0, -hz, -hy],
        ]
    )
    J = np.zeros((10, 10))
    J[:6, :6] = np.eye(6)
    J[:6, 6:9] = -dg / m
    J[:6, 9] = g / (m * m)
    J[6:9, 6:9] = np.eye(3) / m
    J[6:9, 9] = -h / (m * m)
    J[9, 9] = 1.0
    return J


def delta_method(pi: ArrayLike, cov: ArrayLike) -> dict[str, FloatArray | float]:
    """Standard errors of the mass, the CoM offset and the inertia about the CoM (6, ``vec6``) from
    π and its covariance (10, 10), to first order: ``diag(G Σ Gᵀ)^½`` with ``G`` of
    :func:`com_inertia_jacobian`."""
    C = np.asarray(cov, dtype=float)
    if C.shape != (10, 10):
        raise ValueError(f"cov: expected shape (10, 10), got {C.shape}")
    G = com_inertia_jacobian(pi)
    se = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", G, C, G), 0.0))
    return {"inertia_C6": se[:6], "com_B": se[6:9], "mass": float(se[9])}


def _num(x: float) -> str:
    x = float(x)
    return repr(x) if math.isfinite(x) else ".nan"


def _list(xs: Sequence[float]) -> str:
    return "[" + ", ".join(_num(x) for x in xs) + "]"


def _inertia_map(j6: Sequence[float], indent: str) -> list[str]:
    return [f"{indent}{k}: {_num(v)}" for k, v in zip(_J6_KEYS, j6, strict=True)]


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_yaml(result: EstimateResult, *, log_name: str, method: str | None = None) -> str:
    """The YAML text of an estimate (see the module docstring)."""
    params = result.params
    lines = [
        "# freeflyer-estimate export (docs/contracts.md#freeflyer-estimate); SI units, body axes",
        f"log: {_quote(log_name)}",
        f"status: {result.status.value}",
        f"from_data: {'true' if result.from_data else 'false'}",
        f"physically_consistent: {'true' if result.physically_consistent else 'false'}",
    ]
    if method is not None:
        lines.append(f"method: {method}")
    if params is None:
        lines += ["mass: null", "com_B: null", "inertia_com: null", "inertia_B: null", "pi: null"]
        return "\n".join(lines) + "\n"
    lines += [
        f"mass: {_num(params.mass)}  # kg",
        f"com_B: {_list(params.com_B)}  # m, CoM offset C - B",
        "inertia_com:  # kg m^2, about the CoM",
        *_inertia_map(inertia_to_vector6(params.inertia_C), "  "),
        "inertia_B:  # kg m^2, about B",
        *_inertia_map(inertia_to_vector6(params.inertia_B), "  "),
        f"pi: {_list(params.pi)}  # [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m cx, m cy, m cz, m], about B",
    ]
    cov = pi_covariance(result)
    if cov is not None and result.pi is not None:
        d = delta_method(result.pi, cov)
        lines += [
            "standard_errors:",
            f"  scope: {_quote(SE_SCOPE)}",
            f"  pi: {_list(np.sqrt(np.diag(cov)))}",
            f"  mass: {_num(float(d['mass']))}",
            f"  com_B: {_list(np.asarray(d['com_B']))}",
            "  inertia_com:",
            *_inertia_map(np.asarray(d["inertia_C6"]), "    "),
        ]
    return "\n".join(lines) + "\n"


def _xml_attr(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")


def to_urdf(params: InertialParameters, *, log_name: str, status: str, link: str = "body") -> str:
    """A URDF robot with one link whose ``<inertial>`` is the estimate (origin = CoM, inertia about
    the CoM, body axes)."""
    J = params.inertia_C
    x, y, z = (_num(v) for v in params.com_B)
    comment = f"freeflyer-estimate: {log_name}, status {status}".replace("--", "- -")
    return (
        '<?xml version="1.0"?>\n'
        f"<!-- {comment} -->\n"
        '<robot name="freeflyer_estimate">\n'
        f'  <link name="{_xml_attr(link)}">\n'
        "    <inertial>\n"
        f'      <origin xyz="{x} {y} {z}" rpy="0 0 0"/>\n'
        f'      <mass value="{_num(params.mass)}"/>\n'
        f'      <inertia ixx="{_num(J[0, 0])}" ixy="{_num(J[0, 1])}" ixz="{_num(J[0, 2])}" '
        f'iyy="{_num(J[1, 1])}" iyz="{_num(J[1, 2])}" izz="{_num(J[2, 2])}"/>\n'
        "    </inertial>\n"
        "  </link>\n"
        "</robot>\n"
    )


def export_estimate(
    path: str | os.PathLike[str], result: EstimateResult, *, log_name: str, method: str | None = None
) -> None:
    """Write ``result`` to ``path``: YAML for ``.yaml`` / ``.yml``, URDF for ``.urdf``.

    Raises ValueError for another suffix, or for URDF without an estimate."""
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix not in EXPORT_SUFFIXES:
        raise ValueError(f"--export {os.fspath(path)}: expected a file name ending in .yaml, .yml or .urdf")
    if suffix == ".urdf":
        if result.params is None:
            raise ValueError(
                f"--export {os.fspath(path)}: there is no estimate to write as URDF "
                f"(status {result.status.value})"
            )
        text = to_urdf(result.params, log_name=log_name, status=result.status.value)
    else:
        text = to_yaml(result, log_name=log_name, method=method)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
