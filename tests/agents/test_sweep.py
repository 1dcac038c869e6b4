"""agents/sweep.py: a 2-trial Ray Tune sweep on a local Ray instance, the evaluation fanned out over
Ray, the spec and the command line (docs/sweeps.md#sweeps)."""

from __future__ import annotations

import json
import math
import sys

import pytest

from agents import evaluate, sweep

TINY_PPO = {"n_steps": [128], "batch_size": [64], "n_epochs": [1]}
#: Two presets, 2 s episodes, one robot per preset: the smallest sweep that still has a table.
TINY_ENV = {"robots": ["paper", "astrobee"], "duration": 2.0}


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    pytest.importorskip("stable_baselines3")
    sweep.connect_ray(None, 2)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_two_trial_sweep_runs_locally(local_ray, tmp_path):
    spec = sweep.SweepSpec(
        seeds=[0],
        timesteps=256,
        n_envs=2,
        hyper=TINY_PPO,
        reward_variants={"default": {}, "speed2": {"speed_weight": 2.0}},
        env_kwargs=TINY_ENV,
        robots_per_preset=1,
        bootstrap=100,
        progress_every=128,
    )
    assert spec.n_trials() == 2
    record = sweep.run_sweep(spec, tmp_path, verbose=0)
    trials = record["trials"]
    assert [t["status"] for t in trials] == ["ok", "ok"]
    assert sorted(t["config"]["reward"] for t in trials) == ["default", "speed2"]
    assert record["episodes"] == [["paper", evaluate.HELD_OUT_SEED_BASE], ["astrobee", 1_100_000]]
    for t in trials:
        m = t["metrics"]
        for preset in ("paper", "astrobee"):
            assert math.isfinite(m[f"e/{preset}/sampled"]) and m[f"ratio/{preset}/mean"] > 0
        assert m["worst_ratio"] == min(m["worst_ratio/sampled"], m["worst_ratio/mean"])
        run = tmp_path / t["checkpoint"]
        cfg = json.loads((run / "config.json").read_text())
        # the reward variant reaches training only; the evaluation env is the sweep's env_kwargs
        expected = {**TINY_ENV, **({"speed_weight": 2.0} if t["config"]["reward"] == "speed2" else {})}
        assert cfg["env_kwargs"] == expected and cfg["timesteps"] == 256
        # the reported metrics are those of the checkpointed policy on the held-out episodes
        again = evaluate.run_episodes(
            evaluate.learned_strategies(run / "policy.zip"), spec.episodes(), spec.env_kwargs
        )
        assert again == json.loads((run / "episodes.json").read_text())
        assert m["e/paper/sampled"] == again["learned policy (PPO, sampled)"][0]["error"]
    saved = json.loads((tmp_path / "sweep_results.json").read_text())
    assert [t["config"] for t in saved["trials"]] == [t["config"] for t in trials]
    table = (tmp_path / "sweep_results.md").read_text()
    assert table.startswith(
        "| rank | seed | reward | n_steps | batch_size | n_epochs | e paper | e astrobee |"
    )
    assert "| 1 | 0 |" in table and "| 2 | 0 |" in table and "Non-learned strategies" in table


def test_evaluation_fanned_out_over_ray_matches_one_process(local_ray):
    episodes = evaluate.held_out_episodes(None, robots_per_preset=2, presets=("paper_ii", "paper_iii"))
    kwargs = {"duration": 1.0}
    here = evaluate.run_episodes(evaluate.default_strategies(evaluate.SHIPPED_POLICY), episodes, kwargs)
    there = evaluate.evaluate_on_ray(evaluate.SHIPPED_POLICY, episodes, kwargs, n_chunks=3)
    assert list(there) == list(here) and there == here


def test_local_workers_run_at_the_callers_niceness(local_ray):
    import os

    niceness = local_ray.remote(lambda: os.nice(0))
    assert local_ray.get(niceness.remote()) == os.nice(0)


@pytest.mark.parametrize("bad", [-1, 20, 1.5, True, "0"])
def test_worker_niceness_bad_input(bad):
    with pytest.raises(ValueError, match="worker_niceness"):
        sweep.check_worker_niceness(bad)


def test_spec_from_config_file_and_flags(tmp_path):
    cfg = tmp_path / "sweep.json"
    cfg.write_text(
        json.dumps(
            {
                "seeds": [0, 1, 2],
                "timesteps": 1000,
                "hyper": {"learning_rate": [3e-4, 1e-3], "residual_scale": [0.0, 0.25]},
                "reward_variants": {"a": {}, "b": {"workspace_weight": 2.0}},
            }
        )
    )
    args = sweep.build_parser().parse_args(
        ["--out", str(tmp_path), "--config", str(cfg), "--seeds", "4,5", "--param", "n_epochs=5"]
    )
    spec = sweep.spec_from_args(args)
    assert spec.seeds == [4, 5] and spec.timesteps == 1000 and spec.hyper["n_epochs"] == [5]
    assert spec.n_trials() == 2 * 2 * 2 * 2 * 1
    train_args, ppo = sweep.split_hyper(
        {"learning_rate": 1e-3, "residual_scale": 0.25, "n_epochs": 5}, list(spec.hyper)
    )
    assert train_args == {"residual_scale": 0.25} and ppo == {"learning_rate": 1e-3, "n_epochs": 5}


def test_a_trial_with_a_residual_scale_trains_a_residual_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    spec = sweep.SweepSpec(
        timesteps=128,
        n_envs=2,
        hyper={"n_steps": [64], "batch_size": [64], "residual_scale": [0.3], "hold_natural_frequency": [0.2]},
        reward_variants={"w2": {"workspace_weight": 2.0}},
        env_kwargs={"duration": 2.0},
    ).validate()
    config = {"seed": 4, "reward": "w2", "n_steps": 64, "batch_size": 64, "residual_scale": 0.3}
    config["hold_natural_frequency"] = 0.2
    record = sweep.train_trial(tmp_path, spec, config)
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["residual"]["residual_scale"] == 0.3 and cfg["residual"]["hold_natural_frequency"] == 0.2
    assert cfg["env_kwargs"] == {"duration": 2.0, "workspace_weight": 2.0} and cfg["seed"] == 4
    assert cfg["ppo"]["n_steps"] == 64 and "residual_scale" not in cfg["ppo"]
    assert record["residual_scale"] == 0.3 and record["wall_s"] > 0
    assert evaluate.is_residual_policy(tmp_path / "policy.zip")
    with pytest.raises(ValueError, match="hold_natural_frequency"):
        sweep.train_trial(tmp_path / "x", spec, {**config, "residual_scale": 0.0})


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"seeds": []}, "seeds"),
        ({"timesteps": 0}, "timesteps"),
        ({"hyper": {"learning_rate": []}}, "hyper"),
        ({"reward_variants": {"x": 3}}, "reward_variants"),
        ({"robots": 4, "robots_per_preset": 2}, "robots"),
        ({"learning_rate": [1e-3]}, "unknown keys"),
    ],
)
def test_spec_bad_input(data, match):
    with pytest.raises(ValueError, match=match):
        sweep.SweepSpec.from_mapping(data).validate()


def test_without_ray_the_commands_exit_2_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert sweep.main(["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'sweep' extra" in err[0] and err[0].startswith("freeflyer-sweep-excitation:")
    assert evaluate.main(["--no-policy", "--robots", "1", "--ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'sweep' extra" in err[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["--param", "learning_rate"],
        ["--param", "learning_rate=[3e-4,"],
        ["--reward-variant", "x=[1]"],
        ["--cpus-per-trial", "0"],
        ["--num-cpus", "0"],
    ],
)
def test_sweep_bad_arguments_exit_2(argv, tmp_path, capsys):
    pytest.importorskip("ray")
    assert sweep.main(["--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("freeflyer-sweep-excitation:")
