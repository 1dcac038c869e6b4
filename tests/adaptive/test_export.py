"""Export of an estimate (docs/contracts.md#freeflyer-estimate): YAML parsed back, URDF
``<inertial>`` about the CoM, and the delta-method standard errors against Monte Carlo."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from adaptive.export import (
    SE_SCOPE,
    com_inertia_jacobian,
    delta_method,
    export_estimate,
    pi_covariance,
    to_urdf,
)
from adaptive.inertia import InertialParameters, inertia_to_vector6
from adaptive.results import EstimateResult, Status

TRUTH = InertialParameters.from_com_inertia(
    9.6,
    np.array([0.03, -0.02, 0.05]),
    np.array([[0.15, 0.01, -0.02], [0.01, 0.14, 0.005], [-0.02, 0.005, 0.16]]),
)


def _com_inertia(pi: np.ndarray) -> np.ndarray:
    p = InertialParameters.from_pi(pi)
    return np.concatenate([inertia_to_vector6(p.inertia_C), p.com_B, [p.mass]])


def _fit(n_rows: int = 120, sigma: float = 0.05, seed: int = 0):
    """A small linear fit y = Y π + e with white noise: (Y, π̂, EstimateResult)."""
    rng = np.random.default_rng(seed)
    Y = rng.normal(size=(n_rows, 10)) * np.r_[np.full(6, 3.0), np.full(3, 1.0), 0.3]
    y = Y @ TRUTH.pi + rng.normal(0.0, sigma, n_rows)
    Q, R = np.linalg.qr(Y)
    pi = np.linalg.solve(R, Q.T @ y)
    rss = float(np.sum((y - Y @ pi) ** 2))
    res = EstimateResult(1.0, pi, Status.CONVERGED, n_rows, n_rows, rss, 1.0, False, True, R=R)
    return Y, pi, res


def test_jacobian_matches_finite_differences():
    pi = TRUTH.pi
    G = com_inertia_jacobian(pi)
    eps = 1e-6
    num = np.column_stack(
        [(_com_inertia(pi + eps * e) - _com_inertia(pi - eps * e)) / (2 * eps) for e in np.eye(10)]
    )
    np.testing.assert_allclose(G, num, atol=1e-7)
    with pytest.raises(ValueError, match="pi: expected a finite 10-vector with a non-zero mass"):
        com_inertia_jacobian(np.zeros(10))


def test_delta_method_standard_errors_match_monte_carlo():
    Y, pi_hat, res = _fit()
    cov = pi_covariance(res)
    assert cov is not None
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), res.standard_errors, rtol=1e-12)
    d = delta_method(pi_hat, cov)
    # Monte Carlo: refit with fresh noise of the same σ̂ around the fitted π
    rng = np.random.default_rng(1)
    sigma = np.sqrt(res.rss / (res.n_rows - 10))
    draws = []
    for _ in range(3000):
        y = Y @ pi_hat + rng.normal(0.0, sigma, Y.shape[0])
        draws.append(_com_inertia(np.linalg.lstsq(Y, y, rcond=None)[0]))
    mc = np.std(np.array(draws), axis=0, ddof=1)
    # 3000 draws: the sample std is within ~2.6 % (2 sigma) of the true one
    np.testing.assert_allclose(d["inertia_C6"], mc[:6], rtol=0.06)
    np.testing.assert_allclose(d["com_B"], mc[6:9], rtol=0.06)
    assert d["mass"] == pytest.approx(mc[9], rel=0.06)


def test_yaml_parses_back(tmp_path):
    yaml = pytest.importorskip("ruamel.yaml")
    _, pi_hat, res = _fit()
    path = tmp_path / "params.yaml"
    export_estimate(path, res, log_name='run "7".bag', method="dqvi")
    data = yaml.YAML(typ="safe").load(path.read_text())
    p = res.params
    assert data["log"] == 'run "7".bag' and data["status"] == "converged" and data["method"] == "dqvi"
    assert data["from_data"] is True
    assert data["mass"] == p.mass
    assert data["com_B"] == p.com_B.tolist()
    j_c, j_b = inertia_to_vector6(p.inertia_C), inertia_to_vector6(p.inertia_B)
    keys = ["ixx", "iyy", "izz", "ixy", "ixz", "iyz"]
    assert [data["inertia_com"][k] for k in keys] == j_c.tolist()
    assert [data["inertia_B"][k] for k in keys] == j_b.tolist()
    assert data["pi"] == pi_hat.tolist()
    se = data["standard_errors"]
    assert se["scope"] == SE_SCOPE
    np.testing.assert_allclose(se["pi"], res.standard_errors, rtol=1e-12)
    d = delta_method(pi_hat, pi_covariance(res))
    assert se["mass"] == pytest.approx(d["mass"])
    np.testing.assert_allclose([se["inertia_com"][k] for k in keys], d["inertia_C6"])


def test_yaml_without_data_has_no_standard_errors(tmp_path):
    yaml = pytest.importorskip("ruamel.yaml")
    prior = EstimateResult(0.5, TRUTH.pi, Status.WARMING_UP, 3, 0, 0.0, 0.0, False, False)
    export_estimate(tmp_path / "a.yml", prior, log_name="a.csv")
    data = yaml.YAML(typ="safe").load((tmp_path / "a.yml").read_text())
    assert data["status"] == "warming_up" and data["from_data"] is False
    assert "standard_errors" not in data and data["mass"] == TRUTH.mass
    none = EstimateResult(0.5, None, Status.WARMING_UP, 3, 0, 0.0, 0.0, False, False)
    export_estimate(tmp_path / "b.yaml", none, log_name="a.csv")
    data = yaml.YAML(typ="safe").load((tmp_path / "b.yaml").read_text())
    assert data["mass"] is None and data["inertia_com"] is None
    with pytest.raises(ValueError, match="no estimate to write as URDF"):
        export_estimate(tmp_path / "b.urdf", none, log_name="a.csv")
    with pytest.raises(ValueError, match=r"expected a file name ending in \.yaml, \.yml or \.urdf"):
        export_estimate(tmp_path / "b.json", none, log_name="a.csv")


def test_urdf_inertial_is_about_the_com(tmp_path):
    _, _, res = _fit()
    path = tmp_path / "link.urdf"
    export_estimate(path, res, log_name="a--b.bag")
    root = ET.parse(path).getroot()
    inertial = root.find("link/inertial")
    assert inertial is not None
    p = res.params
    xyz = [float(v) for v in inertial.find("origin").get("xyz").split()]
    assert xyz == p.com_B.tolist()
    assert float(inertial.find("mass").get("value")) == p.mass
    el = inertial.find("inertia")
    J = np.array(
        [[float(el.get(f"i{a}{b}" if f"i{a}{b}" in el.attrib else f"i{b}{a}")) for b in "xyz"] for a in "xyz"]
    )
    np.testing.assert_array_equal(J, p.inertia_C)
    assert "freeflyer-estimate" in to_urdf(p, log_name="x", status="converged")
