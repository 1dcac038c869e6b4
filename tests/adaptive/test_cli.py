"""``freeflyer-estimate`` (docs/contracts.md#freeflyer-estimate): JSON schema, trace file, exit status and
one-line errors, via ``main([...])`` and via subprocess (console script and ``python -m adaptive``)."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive.cli import TRACE_COLUMNS, main
from adaptive.inertia import InertialParameters, group_errors
from adaptive.logs import write_log_csv
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

H = 0.05
CONTRACT_KEYS = {"method", "n_samples", "h", "estimate", "physically_consistent", "changes", "warnings"}


def _write_sim_log(path: Path, params=PAPER_MAIN, duration=10.0, twists=True) -> Path:
    n = round(duration / H)
    W = paper_excitation(n, H, params)
    log = log_from_states(simulate(initial_state(), params, W, H), W, H)
    write_log_csv(path, log.t, log.poses, log.wrenches, log.twists if twists else None)
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    bad_truth = InertialParameters.from_com_inertia(
        5.0, np.array([0.05, 0.1, 0.05]), np.diag([0.5, 0.5, 1.5])
    )
    return {
        "main": _write_sim_log(d / "main.csv"),
        "no_twist": _write_sim_log(d / "no_twist.csv", twists=False),
        "inconsistent": _write_sim_log(d / "inconsistent.csv", params=bad_truth, duration=5.0),
    }


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    out = capsys.readouterr().out
    return json.loads(out)


@pytest.mark.parametrize("method", ["dqvi4", "dqvi", "fd"])
def test_json_schema_and_estimate(capsys, logs, method):
    out = _json(capsys, [str(logs["main"]), "--json", "--method", method])
    assert CONTRACT_KEYS <= set(out)
    assert set(out) - CONTRACT_KEYS <= {"status", "n_rows", "t0", "t0_ns", "gaps"}
    assert out["t0"] == 0.0 and out["t0_ns"] == 0 and out["gaps"] == []
    assert out["method"] == method and out["n_samples"] == 200
    assert out["h"] == pytest.approx(H, rel=1e-12)
    assert set(out["estimate"]) == {"mass", "com_B", "inertia_B", "pi"}
    assert np.shape(out["estimate"]["inertia_B"]) == (3, 3) and len(out["estimate"]["pi"]) == 10
    assert out["physically_consistent"] is True
    assert out["changes"] == [] and out["warnings"] == []
    assert out["status"] == "converged"
    est = InertialParameters(out["estimate"]["mass"], out["estimate"]["com_B"], out["estimate"]["inertia_B"])
    np.testing.assert_allclose(est.pi, out["estimate"]["pi"], rtol=1e-12)
    bound = {"dqvi4": 1e-4, "dqvi": 1e-2, "fd": 5e-2}[method]
    assert max(group_errors(est, PAPER_MAIN).values()) < bound


def test_default_is_dqvi4(capsys, logs):
    assert _json(capsys, [str(logs["main"]), "--json"])["method"] == "dqvi4"


def test_trace_file(capsys, logs, tmp_path):
    trace = tmp_path / "trace.csv"
    out = _json(capsys, [str(logs["main"]), "--json", "--trace", str(trace)])
    with open(trace, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRACE_COLUMNS
    assert len(rows) == 1 + out["n_samples"]
    t = np.array([float(r[0]) for r in rows[1:]])
    np.testing.assert_allclose(t, H * np.arange(out["n_samples"]), atol=1e-12)
    assert rows[1][1:11] == [""] * 10 and rows[1][11] == "warming_up"
    last = rows[-1]
    assert last[11] == "converged"
    est = out["estimate"]
    J = np.array(est["inertia_B"])
    expected = [est["mass"], *est["com_B"], J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
    np.testing.assert_allclose([float(x) for x in last[1:11]], expected, rtol=1e-12)
    statuses = {r[11] for r in rows[1:]}
    assert statuses <= {"warming_up", "converged", "insufficient_excitation"}


def test_human_readable_table(capsys, logs):
    assert main([str(logs["main"])]) == 0
    out = capsys.readouterr().out
    assert "status: converged" in out and "mass" in out and "physically consistent: yes" in out


def test_consistency_flag(capsys, logs):
    on = _json(capsys, [str(logs["inconsistent"]), "--json", "--method", "dqvi"])
    assert on["physically_consistent"] is True
    off = _json(capsys, [str(logs["inconsistent"]), "--json", "--method", "dqvi", "--no-consistency"])
    assert off["physically_consistent"] is False
    assert off["estimate"]["pi"] != on["estimate"]["pi"]


def test_forgetting_option_changes_the_fit(capsys, logs):
    a = _json(capsys, [str(logs["main"]), "--json", "--method", "dqvi"])
    b = _json(capsys, [str(logs["main"]), "--json", "--method", "dqvi", "--forgetting", "0.9"])
    assert a["estimate"]["pi"] != b["estimate"]["pi"]
    assert b["physically_consistent"] is True


def test_instruments_option_fits_by_instrumental_variables(capsys, logs):
    a = _json(capsys, [str(logs["main"]), "--json"])
    b = _json(capsys, [str(logs["main"]), "--json", "--instruments", "6"])
    assert a["estimate"]["pi"] != b["estimate"]["pi"]
    assert b["status"] == "converged" and b["physically_consistent"] is True
    # on these noise-free data both fits are (nearly) exact
    np.testing.assert_allclose(b["estimate"]["pi"], a["estimate"]["pi"], rtol=1e-4, atol=1e-6)


def test_rejected_steps_are_reported_as_warnings(capsys, tmp_path):
    """Set (iii) under the unscaled excitation spins beyond |ω| h = π (docs/table1.md)."""
    from adaptive.robots import PAPER_SET_III

    n = 600
    W = paper_excitation(n, H, PAPER_SET_III, body_scaled=False)
    log = log_from_states(simulate(initial_state(), PAPER_SET_III, W, H), W, H)
    path = tmp_path / "spin.csv"
    write_log_csv(path, log.t, log.poses, log.wrenches, log.twists)
    out = _json(capsys, [str(path), "--json", "--method", "dqvi"])
    assert out["warnings"] and all("rejected" in w for w in out["warnings"])
    # it spins too fast from 0.3 s on: too few rows are left for any estimate, and none is invented
    assert out["status"] == "rejected_step"
    assert out["estimate"] is None and out["physically_consistent"] is False


def _bad(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("freeflyer-estimate: error: ")
    assert "Traceback" not in err
    assert match in err, err


def test_bad_input_exit_2_with_one_line(capsys, logs, tmp_path):
    good = str(logs["main"])
    _bad(capsys, [str(tmp_path / "missing.csv")], "missing.csv: no such file")
    _bad(capsys, [str(tmp_path)], "is a directory")
    _bad(capsys, [], "LOG")
    _bad(capsys, [good, "--method", "dqvi3"], "--method")
    _bad(capsys, [good, "--forgetting", "0"], "--forgetting")
    _bad(capsys, [good, "--forgetting", "abc"], "--forgetting")
    _bad(capsys, [good, "--instruments", "2"], "--instruments")
    _bad(capsys, [good, "--smooth", "4"], "--smooth")
    _bad(capsys, [good, "--smooth", "fancy"], "--smooth")
    _bad(capsys, [good, "--smooth", "3"], "--smooth")
    _bad(capsys, [good, "--bogus"], "unrecognized arguments")
    _bad(capsys, [str(logs["no_twist"]), "--method", "fd"], "needs the twist columns")
    _bad(capsys, [good, "--trace", str(tmp_path / "no" / "dir" / "t.csv")], "--trace")
    text = Path(good).read_text().splitlines()
    cells = text[5].split(",")
    cells[4] = "nan"  # qw of data row 5
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join([*text[:5], ",".join(cells), *text[6:]]) + "\n")
    _bad(capsys, [str(broken)], "line 6 (data row 5), column 'qw'")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    assert main([str(binary)]) == 2
    capsys.readouterr()


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "--detect-changes" in capsys.readouterr().out


@pytest.mark.parametrize("how", ["console_script", "module"])
def test_subprocess(logs, tmp_path, how):
    if how == "console_script":
        exe = shutil.which("freeflyer-estimate") or str(Path(sys.executable).parent / "freeflyer-estimate")
        if not Path(exe).exists():
            pytest.skip("console script not installed")
        cmd = [exe]
    else:
        cmd = [sys.executable, "-m", "adaptive"]
    ok = subprocess.run([*cmd, str(logs["main"]), "--json"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["physically_consistent"] is True
    bad = subprocess.run([*cmd, str(tmp_path / "nope.csv")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stdout == "" and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def test_detect_changes_reports_the_grasp_time(capsys, tmp_path):
    """A log from FreeFlyer-v0 with a 2 kg grasp at 10 s (momentum conserved, paper wrench noise):
    --detect-changes reports one change within 0.2 s after it; without it, "changes" is empty."""
    import gymnasium as gym

    import freeflyer_env  # noqa: F401
    from freeflyer_env.payload import Payload, grasp

    n = round(16.0 / H)
    W = paper_excitation(n, H, PAPER_MAIN)
    env = gym.make(
        "FreeFlyer-v0",
        payloads=[grasp(10.0, Payload.box(mass=2.0, size=[0.1] * 3, com_B=[0.3, -0.2, 0.15]))],
        max_episode_steps=n + 1,  # (None keeps the registered 400-step limit)
        torque_noise_std=paper_noise(H).wrench,
        force_noise_std=paper_noise(H).wrench,
        max_position_error=float("inf"),
    )
    obs, _ = env.reset(seed=3, options={"state": initial_state()})
    t, poses, wrenches = [], [], []
    for k in range(n):
        t.append(k * H)
        poses.append(obs[:7].copy())
        obs, _, _, _, info = env.step(W[k] / np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0]))
        wrenches.append(info["wrench_commanded_B"])
    path = tmp_path / "grasp.csv"
    write_log_csv(path, t, poses, wrenches)
    on = _json(capsys, [str(path), "--json", "--detect-changes"])
    assert len(on["changes"]) == 1 and 10.0 < on["changes"][0] <= 10.2 + 1e-9
    assert on["status"] == "converged" and on["n_rows"] > 0
    # the final estimate is the payload-carrying body's (7 kg), fitted from the data after the grasp
    assert abs(on["estimate"]["mass"] - 7.0) < 0.07
    off = _json(capsys, [str(path), "--json"])
    assert off["changes"] == []
    assert abs(off["estimate"]["mass"] - 7.0) > 0.2  # the old rows bias the fit without detection
    assert main([str(path), "--detect-changes"]) == 0
    assert "change: detected at t = 10.1" in capsys.readouterr().out


def test_smooth_auto_and_window_on_noisy_poses(capsys, tmp_path):
    """A log with 0.1 mm / 0.01° pose noise from FreeFlyer-v0's sensor model: the default
    (--smooth auto) and --smooth 13 give the mass within 0.5 %; --smooth none is biased by the
    noise (errors in variables, docs/smoothing.md#error-model)."""
    import gymnasium as gym

    import freeflyer_env  # noqa: F401

    n = round(20.0 / H)
    W = paper_excitation(n, H, PAPER_MAIN)
    env = gym.make(
        "FreeFlyer-v0",
        max_episode_steps=n + 1,
        torque_noise_std=paper_noise(H).wrench,
        force_noise_std=paper_noise(H).wrench,
        position_noise_std=1e-4,
        attitude_noise_std=np.radians(0.01),
        max_position_error=float("inf"),
    )
    obs, _ = env.reset(seed=4, options={"state": initial_state()})
    t, poses = [], []
    for k in range(n):
        t.append(k * H)
        poses.append(obs[:7].copy())
        obs, _, _, _, _ = env.step(W[k] / np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0]))
    path = tmp_path / "noisy.csv"
    write_log_csv(path, t, poses, W)
    for extra in ([], ["--smooth", "13"]):
        out = _json(capsys, [str(path), "--json", *extra])
        assert abs(out["estimate"]["mass"] - 5.0) < 0.025, (extra, out["estimate"]["mass"])
    raw = _json(capsys, [str(path), "--json", "--smooth", "none"])
    assert abs(raw["estimate"]["mass"] - 5.0) > 0.25
    assert main([str(path)]) == 0
    assert "smoothing auto (chose window" in capsys.readouterr().out


# --- ROS bags, the bag flags, export -------------------------------------------------------------

COM0 = np.array([0.02, -0.015, 0.03])
T0_NS = 1_700_000_000_250_000_000


@pytest.fixture(scope="module")
def bags(tmp_path_factory, logs) -> dict[str, Path]:
    pytest.importorskip("rosbags")
    from adaptive.bags import write_bag
    from adaptive.logs import read_log_csv

    d = tmp_path_factory.mktemp("bags")
    log = read_log_csv(logs["no_twist"])
    out = {}
    for storage, name in (("ros1", "astrobee.bag"), ("sqlite3", "astrobee_ros2"), ("mcap", "astrobee_mcap")):
        write_bag(d / name, log, storage=storage, configured_com=COM0, mass=9.6, t0_ns=T0_NS)
        out[storage] = d / name
    write_bag(
        d / "generic.bag",
        log,
        pose_topic="/pose",
        pose_type="geometry_msgs/msg/PoseStamped",
        wrench_topic="/wrench",
        wrench_type="geometry_msgs/msg/WrenchStamped",
        t0_ns=T0_NS,
    )
    out["generic"] = d / "generic.bag"
    return out


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_astrobee_bag_gives_the_csv_estimate(capsys, logs, bags, storage):
    ref = _json(capsys, [str(logs["no_twist"]), "--json"])
    out = _json(capsys, [str(bags[storage]), "--json"])  # defaults: Astrobee topics, configured CoM
    assert out["t0_ns"] == T0_NS and out["t0"] == T0_NS / 1e9 and out["gaps"] == []
    assert out["n_samples"] == ref["n_samples"] and out["status"] == "converged"
    assert out["h"] == pytest.approx(ref["h"], rel=1e-12)
    np.testing.assert_allclose(out["estimate"]["pi"], ref["estimate"]["pi"], rtol=1e-8, atol=1e-12)
    # the same bag read as if the torque were about B is a different (biased) fit
    biased = _json(capsys, [str(bags[storage]), "--json", "--torque-about", "B"])
    assert max(
        group_errors(InertialParameters.from_pi(biased["estimate"]["pi"]), PAPER_MAIN).values()
    ) > 10 * max(group_errors(InertialParameters.from_pi(out["estimate"]["pi"]), PAPER_MAIN).values())


def test_generic_bag_and_explicit_topics(capsys, logs, bags):
    ref = _json(capsys, [str(logs["no_twist"]), "--json"])
    out = _json(capsys, [str(bags["generic"]), "--json"])
    np.testing.assert_allclose(out["estimate"]["pi"], ref["estimate"]["pi"], rtol=1e-8, atol=1e-12)
    again = _json(
        capsys,
        [
            str(bags["generic"]),
            "--json",
            "--pose-topic",
            "/pose",
            "--wrench-topic",
            "/wrench",
            "--time",
            "record",
        ],
    )
    np.testing.assert_allclose(again["estimate"]["pi"], out["estimate"]["pi"], rtol=1e-8, atol=1e-12)
    table = main([str(bags["generic"])]) == 0 and capsys.readouterr().out
    assert "generic.bag: 200 samples" in table


def test_csv_torque_about_a_point(capsys, tmp_path, logs):
    from adaptive.logs import read_log_csv

    log = read_log_csv(logs["no_twist"])
    W = log.wrenches.copy()
    W[:, :3] -= np.cross(COM0, W[:, 3:])  # logged about COM0
    path = tmp_path / "about_c0.csv"
    write_log_csv(path, log.t, log.poses, W)
    ref = _json(capsys, [str(logs["no_twist"]), "--json"])
    out = _json(capsys, [str(path), "--json", "--torque-about", ",".join(repr(float(x)) for x in COM0)])
    np.testing.assert_allclose(out["estimate"]["pi"], ref["estimate"]["pi"], rtol=1e-8, atol=1e-12)


def test_export_yaml_and_urdf(capsys, tmp_path, bags):
    import xml.etree.ElementTree as ET

    yaml = pytest.importorskip("ruamel.yaml")
    y, u = tmp_path / "params.yaml", tmp_path / "link.urdf"
    out = _json(capsys, [str(bags["ros1"]), "--json", "--export", str(y), "--export", str(u)])
    data = yaml.YAML(typ="safe").load(y.read_text())
    est = InertialParameters.from_pi(out["estimate"]["pi"])
    assert data["log"] == "astrobee.bag" and data["status"] == "converged" and data["method"] == "dqvi4"
    assert data["mass"] == pytest.approx(est.mass, rel=1e-12)
    assert len(data["standard_errors"]["pi"]) == 10 and data["standard_errors"]["mass"] > 0
    inertial = ET.parse(u).getroot().find("link/inertial")
    xyz = [float(v) for v in inertial.find("origin").get("xyz").split()]
    np.testing.assert_allclose(xyz, est.com_B, rtol=1e-12)
    assert float(inertial.find("inertia").get("ixx")) == pytest.approx(est.inertia_C[0, 0], rel=1e-12)


def test_bag_bad_input_exit_2_with_one_line(capsys, logs, bags, tmp_path):
    good_csv, bag = str(logs["main"]), str(bags["ros1"])
    _bad(
        capsys,
        [bag, "--pose-topic", "/nope"],
        "--pose-topic /nope: no such topic; the bag has /gnc/ctl/command",
    )
    _bad(capsys, [bag, "--wrench-topic", "/gnc/ekf"], "carries no wrench field")
    _bad(capsys, [str(bags["generic"]), "--torque-about", "configured-com"], "needs an inertia topic")
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 40)
    _bad(capsys, [str(garbage)], "garbage.bag: cannot read the bag")
    mcap = tmp_path / "garbage.mcap"
    mcap.write_bytes(b"not an mcap file")
    _bad(capsys, [str(mcap)], "garbage.mcap: cannot read the bag")
    _bad(capsys, [str(tmp_path / "missing.bag")], "missing.bag: no such file")
    _bad(capsys, [good_csv, "--pose-topic", "/gnc/ekf"], "--pose-topic: only for ROS bags")
    _bad(capsys, [good_csv, "--time", "record"], "--time record: only for ROS bags")
    _bad(capsys, [good_csv, "--torque-about", "configured-com"], "only for ROS bags")
    _bad(capsys, [good_csv, "--torque-about", "1,2"], "--torque-about")
    _bad(capsys, [good_csv, "--time", "wall"], "--time")
    _bad(capsys, [good_csv, "--export", str(tmp_path / "p.json")], "--export")
    _bad(capsys, [good_csv, "--export", str(tmp_path / "no" / "dir" / "p.yaml")], "--export")
    _bad(capsys, [str(bags["ros1"]), "--method", "fd"], "needs the twist columns")


# --- irregular and asynchronous logs (the estimator of branch online) -----------------------------


def _simulate_at(pose_t: np.ndarray, command_t: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Poses (N, 7) of PAPER_MAIN at ``pose_t`` under the commands held from their stamps."""
    from freeflyer_env.dynamics import RigidBodyModel, integrate_interval
    from freeflyer_env.state import pose_from_state

    model = RigidBodyModel.from_params(PAPER_MAIN)
    events = np.union1d(pose_t, command_t)
    active = np.searchsorted(command_t, events, side="right") - 1
    x, states = initial_state(), {}
    states[events[0]] = x
    for m in range(1, len(events)):
        i = active[m - 1]
        x = integrate_interval(x, model, W[i] if i >= 0 else np.zeros(6), events[m] - events[m - 1])
        states[events[m]] = x
    return pose_from_state(np.array([states[tp] for tp in pose_t]))


def _jitter(n: int, seed: int, offset: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (np.arange(n) + offset + np.clip(rng.normal(0.0, 0.1, n), -0.3, 0.3)) * H


def _err(out: dict) -> float:
    return max(group_errors(InertialParameters.from_pi(out["estimate"]["pi"]), PAPER_MAIN).values())


def test_jittered_and_gapped_csv(capsys, logs, tmp_path):
    from adaptive.logs import read_log_csv

    uniform = _err(_json(capsys, [str(logs["no_twist"]), "--json", "--method", "dqvi"]))
    n = 200
    W = paper_excitation(n, H, PAPER_MAIN)
    # 10 % timing jitter on the rows (each wrench held until the next row)
    t = _jitter(n, 0)
    jit = tmp_path / "jitter.csv"
    write_log_csv(jit, t, _simulate_at(t, t, W), W)
    dqvi = _json(capsys, [str(jit), "--json", "--method", "dqvi"])
    default = _json(capsys, [str(jit), "--json"])
    assert default["gaps"] == [] and default["status"] == "converged" and default["method"] == "dqvi4"
    assert default["h"] == pytest.approx(float(np.median(np.diff(read_log_csv(jit).t))), rel=1e-12)
    assert _err(dqvi) <= 1.5 * uniform and _err(default) <= _err(dqvi)
    # missing rows: the command there is unknown; a gap, reported, and the fit goes on
    log = read_log_csv(logs["no_twist"])
    keep = np.ones(log.n_samples, dtype=bool)
    keep[[50, 51, 120]] = False
    gap = tmp_path / "gap.csv"
    write_log_csv(gap, log.t[keep], log.poses[keep], log.wrenches[keep])
    out = _json(capsys, [str(gap), "--json", "--method", "dqvi"])
    expected = [[log.t[49], log.t[52]], [log.t[119], log.t[121]]]
    np.testing.assert_allclose(out["gaps"], expected, rtol=0, atol=1e-12)
    assert sum("gap" in w for w in out["warnings"]) == 2 and out["status"] == "converged"
    assert _err(out) <= 1.5 * uniform


def test_online_asynchronous_api_and_the_cli_agree_on_a_bag(capsys, logs, tmp_path):
    pytest.importorskip("rosbags")
    import warnings

    from adaptive.bags import read_bag, write_bag
    from adaptive.estimator import OnlineEstimator
    from adaptive.logs import validate_log_arrays

    uniform = _err(_json(capsys, [str(logs["no_twist"]), "--json", "--method", "dqvi"]))
    n = 200
    command_t = H * np.arange(n)
    W = paper_excitation(n, H, PAPER_MAIN)
    pose_t = _jitter(n, 1, offset=0.5)  # poses half a step after the commands, 10 % jitter
    keep = np.ones(n, dtype=bool)
    keep[[30, 90, 91, 92, 93]] = False  # lost poses and an outage
    pose_t = pose_t[keep]
    alog = validate_log_arrays(
        pose_t, _simulate_at(pose_t, command_t, W), None, command_t=command_t, command_wrenches=W
    )
    path = tmp_path / "async.bag"
    write_bag(path, alog, configured_com=COM0, t0_ns=T0_NS)
    out = _json(capsys, [str(path), "--json", "--method", "dqvi"])
    assert len(out["gaps"]) == 1 and out["t0_ns"] == T0_NS and out["status"] == "converged"
    assert _err(out) <= 1.5 * uniform
    bag = read_bag(path)
    est = OnlineEstimator("dqvi", bag.h)
    events = sorted(
        [(c, 0, i) for i, c in enumerate(bag.command_t)] + [(p, 1, i) for i, p in enumerate(bag.t)]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for t, kind, i in events:
            if kind == 0:
                est.add_command(t, bag.command_wrenches[i])
            else:
                res = est.add_pose(t, bag.poses[i])
    assert res.status.value == "converged"
    np.testing.assert_array_equal(out["estimate"]["pi"], res.pi)  # the same estimate, bit for bit
    assert _err(_json(capsys, [str(path), "--json"])) <= _err(out)  # the default, dqvi4, is not worse


def test_fd_on_an_odometry_bag(capsys, logs, tmp_path):
    pytest.importorskip("rosbags")
    from adaptive.bags import write_bag
    from adaptive.logs import read_log_csv

    log = read_log_csv(logs["main"])
    path = tmp_path / "odom.bag"
    write_bag(
        path,
        log,
        pose_topic="/odom",
        pose_type="nav_msgs/msg/Odometry",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    ref = _json(capsys, [str(logs["main"]), "--json", "--method", "fd"])
    out = _json(capsys, [str(path), "--json", "--method", "fd"])
    np.testing.assert_allclose(out["estimate"]["pi"], ref["estimate"]["pi"], rtol=1e-8, atol=1e-12)


def test_smooth_window_capped_by_the_log_and_the_bound(capsys, logs):
    """docs/smoothing.md#window-bound: --smooth N is at most the log's samples and MAX_WINDOW."""
    from adaptive.smoothing import MAX_WINDOW

    n = 200  # the 10 s main log at h = 0.05 s
    _bad(
        capsys,
        [str(logs["main"]), "--smooth", str(n + 1)],
        f"--smooth {n + 1}: the window is longer than the log",
    )
    _bad(capsys, [str(logs["main"]), "--smooth", str(MAX_WINDOW + 2)], f"at most {MAX_WINDOW} samples")
    _bad(capsys, [str(logs["main"]), "--smooth", "100001"], "argument --smooth")
    out = _json(capsys, [str(logs["main"]), "--json", "--smooth", str(n - 1)])  # the largest odd N that fits
    assert out["estimate"] is None or np.isfinite(out["estimate"]["mass"])


def test_no_contradictory_messages_without_an_estimate():
    """ "estimate: none" never comes with "the last good estimate was kept"; a final
    insufficient_excitation is explained in one warning."""
    from adaptive.cli import _final_warnings, _run_warnings
    from adaptive.estimator import EstimationRun
    from adaptive.results import EstimateResult, Status

    kept = "the SDP failed at the last sample; the last good estimate was kept"
    for status in (Status.SOLVER_FAILURE, Status.INSUFFICIENT_EXCITATION):
        final = EstimateResult(1.0, None, status, 10, 60, 0.0, 0.0, False, False)
        run = EstimationRun(final, [final], [], [kept], "dqvi4", H)
        assert _run_warnings(run) == ["the SDP failed at the last sample; there was no earlier good estimate"]
        explained = _final_warnings(run)
        assert len(explained) == (status is Status.INSUFFICIENT_EXCITATION)
        assert all("there is no estimate" in w for w in explained)
    with_pi = EstimateResult(1.0, PAPER_MAIN.pi, Status.SOLVER_FAILURE, 10, 60, 0.0, 0.0, False, False)
    assert _run_warnings(EstimationRun(with_pi, [with_pi], [], [kept], "dqvi4", H)) == [kept]
