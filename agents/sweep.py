"""Sweeps of excitation-policy training on Ray Tune (the ``sweep`` extra; docs/sweeps.md#sweeps).

A sweep is the grid of training seeds × hyper-parameters × reward variants.  Each trial trains a
policy with :func:`agents.train.train` (or :func:`agents.residual.train_residual` when the trial's
``residual_scale`` is set), evaluates it on the held-out robots of :mod:`agents.evaluate` and
reports its per-preset metrics to Tune; the non-learned baselines are evaluated once, before the
trials, as Ray tasks, on the same episodes, and every trial's ratios are computed against them.
The sweep writes ``OUT/sweep_results.md`` and ``OUT/sweep_results.json`` (one row per trial: its
configuration, median e per preset, worst ratio to the best non-learned strategy, episodes outside
the box, training time), and each trial's run directory (policy, config, learning curve, summary)
is the trial's Tune checkpoint under the storage path.

Where it runs: ``ray.init()`` on this machine by default (``--num-cpus``, default all cores); with
``--address`` or the ``RAY_ADDRESS`` environment variable it joins a running cluster instead (no
code change; every node needs this package with the ``rl`` and ``sweep`` extras, and
``--storage-path`` should then be storage all nodes share).  Resources per trial are flags.

Usage (console script ``freeflyer-sweep-excitation``)::

    freeflyer-sweep-excitation --out runs/sweep --seeds 0,1 --timesteps 300000 \\
        --param 'learning_rate=[3e-4, 1e-3]' --reward-variant 'default={}' \\
        --reward-variant 'speed2={"speed_weight": 2.0}' --robots-per-preset 6

or ``--config sweep.json`` (or ``.yaml``) with the keys of :class:`SweepSpec`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate import (
    HELD_OUT_SEED_BASE,
    held_out_episodes,
    is_learned,
    learned_strategies,
    per_preset_summary,
    per_preset_table,
    run_episodes,
    worst_ratio,
)
from freeflyer_env.envs.excitation import DEFAULT_PRESETS

#: The one line printed when Ray Tune is missing.
RAY_MISSING = "Ray Tune is not installed: install the 'sweep' extra (pip install 'freeflyer[sweep]')"
#: Hyper-parameters that are arguments of the training function, not PPO keyword arguments.
TRAIN_ARGUMENTS = ("net_arch", "log_std_init", "n_envs", "residual_scale", "hold_natural_frequency")
#: The metric Tune ranks trials by (lower is better; ≤ 1 meets the per-preset goal).
METRIC = "worst_ratio"


class RayMissing(RuntimeError):
    """Ray (with Tune) cannot be imported."""


def import_ray():
    """``(ray, ray.tune)``, or :class:`RayMissing` with :data:`RAY_MISSING`."""
    try:
        import ray
        from ray import tune
    except ImportError:
        raise RayMissing(RAY_MISSING) from None
    return ray, tune


def check_worker_niceness(worker_niceness: int) -> int:
    """``worker_niceness`` as an int in [0, 19]; ``ValueError`` naming it otherwise."""
    n = worker_niceness
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 19:
        raise ValueError(f"worker_niceness: expected an integer in [0, 19], got {worker_niceness!r}")
    return int(worker_niceness)


def connect_ray(
    address: str | None = None,
    num_cpus: int | None = None,
    runtime_env: dict | None = None,
    worker_niceness: int = 0,
):
    """Start or join Ray: ``address`` (or ``RAY_ADDRESS``) joins that cluster; otherwise a local
    instance with ``num_cpus`` CPUs (default all cores), without the dashboard; an instance this
    process already started is reused.  Returns ``ray``.

    ``worker_niceness`` is what a local instance's workers add to the niceness they inherit from
    this process (Ray's ``worker_niceness`` system setting, whose own default is 15).  The default 0
    runs them at the caller's priority: the driver only waits for them, so the work is theirs, and
    ``nice -n 5 freeflyer-sweep-excitation …`` lowers them all together (see
    docs/sweeps.md#worker-priority).  A cluster keeps the niceness its nodes were started with."""
    ray, _ = import_ray()
    if ray.is_initialized():  # already connected (e.g. by the caller): use that instance
        return ray
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"num_cpus: expected a positive integer, got {num_cpus!r}")
    niceness = check_worker_niceness(worker_niceness)
    common: dict[str, Any] = {"logging_level": logging.WARNING, "runtime_env": runtime_env}
    if address or os.environ.get("RAY_ADDRESS"):
        ray.init(address=address or None, **common)  # None: ray.init reads RAY_ADDRESS itself
    else:
        ray.init(
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            _system_config={"worker_niceness": niceness},
            **common,
        )
    return ray


# ---------------------------------------------------------------------------- the sweep's spec
@dataclasses.dataclass
class SweepSpec:
    """What a sweep trains and how it evaluates (the keys of a ``--config`` file).

    ``hyper`` maps a PPO keyword argument (``learning_rate``, ``n_steps``, …) or one of
    :data:`TRAIN_ARGUMENTS` to the list of values to sweep; ``reward_variants`` maps a name to env
    keyword arguments merged into ``env_kwargs`` for *training* only (the evaluation always uses
    ``env_kwargs``, so the trials are compared on the same task)."""

    seeds: list[int] = dataclasses.field(default_factory=lambda: [0])
    timesteps: int = 1_200_000
    n_envs: int = 8
    hyper: dict[str, list[Any]] = dataclasses.field(default_factory=dict)
    reward_variants: dict[str, dict[str, Any]] = dataclasses.field(default_factory=lambda: {"default": {}})
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    robots_per_preset: int | None = 6
    robots: int | None = None
    seed_base: int = HELD_OUT_SEED_BASE
    bootstrap: int = 1000
    progress_every: int = 10_000

    def validate(self) -> SweepSpec:
        if not self.seeds or not all(isinstance(s, int) and s >= 0 for s in self.seeds):
            raise ValueError(f"seeds: expected a non-empty list of non-negative integers, got {self.seeds!r}")
        for name in ("timesteps", "n_envs", "bootstrap", "progress_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if not isinstance(self.hyper, dict) or not all(
            isinstance(v, list) and v for v in self.hyper.values()
        ):
            raise ValueError(f"hyper: expected a mapping of names to non-empty lists, got {self.hyper!r}")
        if not isinstance(self.reward_variants, dict) or not self.reward_variants:
            raise ValueError("reward_variants: expected a non-empty mapping of names to env kwargs")
        for name, kw in self.reward_variants.items():
            if not isinstance(kw, dict):
                raise ValueError(f"reward_variants[{name!r}]: expected a mapping of env kwargs, got {kw!r}")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"env_kwargs: expected a mapping, got {self.env_kwargs!r}")
        if self.robots is not None and self.robots_per_preset is not None:
            raise ValueError("robots, robots_per_preset: give one of them")
        self.episodes()  # validates robots, robots_per_preset, seed_base
        return self

    @classmethod
    def from_mapping(cls, data: dict[str, Any]) -> SweepSpec:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"config: unknown keys {unknown}; expected some of {sorted(known)}")
        return cls(**data)

    def presets(self) -> tuple[str, ...]:
        robots = self.env_kwargs.get("robots", DEFAULT_PRESETS)
        return (robots,) if isinstance(robots, str) else tuple(robots)

    def episodes(self) -> list[tuple[str | None, int]]:
        n = 24 if self.robots is None and self.robots_per_preset is None else self.robots
        return held_out_episodes(n, self.robots_per_preset, self.seed_base, self.presets())

    def n_trials(self) -> int:
        return len(self.seeds) * len(self.reward_variants) * math.prod(len(v) for v in self.hyper.values())


def load_config(path: str | Path) -> dict[str, Any]:
    """A JSON (or, with PyYAML, YAML) mapping from ``path``."""
    p = Path(path)
    text = p.read_text()
    if p.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ValueError("config: reading YAML needs PyYAML (or give a .json file)") from None
        data = yaml.safe_load(text)
    else:
        data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"config: expected a mapping in {p}, got {type(data).__name__}")
    return data


# ---------------------------------------------------------------------------- one trial
def split_hyper(config: dict[str, Any], names: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The trial's swept values split into (training-function arguments, PPO keyword arguments)."""
    train_args = {k: config[k] for k in names if k in TRAIN_ARGUMENTS}
    ppo = {k: config[k] for k in names if k not in TRAIN_ARGUMENTS}
    return train_args, ppo


def train_trial(out: Path, spec: SweepSpec, config: dict[str, Any]) -> dict[str, Any]:
    """Train the policy of one trial into ``out``; returns the training record."""
    from agents import residual, train

    train_args, ppo = split_hyper(config, list(spec.hyper))
    env_kwargs = {**spec.env_kwargs, **spec.reward_variants[config["reward"]]}
    kwargs: dict[str, Any] = {
        "timesteps": spec.timesteps,
        "seed": int(config["seed"]),
        "n_envs": int(train_args.get("n_envs", spec.n_envs)),
        "env_kwargs": env_kwargs,
        "ppo_kwargs": ppo,
        "progress_every": spec.progress_every,
    }
    if "net_arch" in train_args:
        kwargs["net_arch"] = [int(x) for x in train_args["net_arch"]]
    if "log_std_init" in train_args:
        kwargs["log_std_init"] = float(train_args["log_std_init"])
    scale = train_args.get("residual_scale")
    t0 = time.perf_counter()
    hold = float(train_args.get("hold_natural_frequency", 0.0))
    if scale:  # None or 0: the plain policy
        residual.train_residual(out, residual_scale=float(scale), hold_natural_frequency=hold, **kwargs)
    elif hold:
        raise ValueError("hold_natural_frequency: a hold needs a residual policy (residual_scale > 0)")
    else:
        train.train(out, **kwargs)
    return {"wall_s": time.perf_counter() - t0, "residual_scale": scale or 0.0, "hold": hold}


def trial_metrics(summary: dict[str, dict[str, Any]], records: dict[str, list[dict[str, Any]]]) -> dict:
    """Flat metrics of one trial: per preset and learned strategy (``sampled`` / ``mean``) the median
    e and the ratio, the worst ratio of each, ``worst_ratio`` (the better of the two ways of running
    the policy) and the episodes outside the box."""
    metrics: dict[str, Any] = {}
    best = math.inf
    for name in (n for n in records if is_learned(n)):
        tag = "mean" if "mean action" in name else "sampled"
        for preset, entry in summary.items():
            metrics[f"e/{preset}/{tag}"] = entry["median"][name]
            metrics[f"ratio/{preset}/{tag}"] = entry["ratio"][name]
        w = worst_ratio(summary, name)
        metrics[f"worst_ratio/{tag}"] = w
        metrics[f"episodes_outside/{tag}"] = sum(r["steps_outside"] > 0 for r in records[name])
        if w < best:
            best, metrics["best_learned"] = w, tag
    metrics[METRIC] = best
    return metrics


def run_trial(
    config: dict[str, Any], spec: dict[str, Any], baseline: dict[str, list[dict[str, Any]]]
) -> None:
    """The Tune trainable: train, evaluate, report metrics and the run directory as checkpoint."""
    from ray import tune

    s = SweepSpec.from_mapping(spec)
    out = Path(tune.get_context().get_trial_dir()) / "run"
    record = train_trial(out, s, config)
    learned = run_episodes(learned_strategies(out / "policy.zip"), s.episodes(), s.env_kwargs)
    summary = per_preset_summary({**learned, **baseline}, n_boot=s.bootstrap)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "episodes.json").write_text(json.dumps(learned, indent=1))
    metrics = {**trial_metrics(summary, learned), "train_wall_s": record["wall_s"]}
    metrics["train_steps_per_s"] = s.timesteps / max(record["wall_s"], 1e-9)
    tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(out)))


# ---------------------------------------------------------------------------- the sweep
def param_space(spec: SweepSpec, tune: Any) -> dict[str, Any]:
    space: dict[str, Any] = {
        "seed": tune.grid_search(list(spec.seeds)),
        "reward": tune.grid_search(list(spec.reward_variants)),
    }
    space.update({k: tune.grid_search(list(v)) for k, v in spec.hyper.items()})
    return space


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    name: str = "excitation_sweep",
    cpus_per_trial: float = 1.0,
    gpus_per_trial: float = 0.0,
    max_concurrent: int = 0,
    storage_path: str | None = None,
    verbose: int = 1,
) -> dict[str, Any]:
    """Run the sweep on the connected Ray (see :func:`connect_ray`); returns the results record
    (also written to ``OUT/sweep_results.json`` and ``.md``)."""
    from agents.evaluate import evaluate_on_ray

    ray, tune = import_ray()
    spec.validate()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    episodes = spec.episodes()
    baseline = evaluate_on_ray(None, episodes, spec.env_kwargs, baselines=True)
    baseline_s = time.perf_counter() - t0
    trainable = tune.with_resources(
        tune.with_parameters(run_trial, spec=dataclasses.asdict(spec), baseline=baseline),
        {"cpu": cpus_per_trial, "gpu": gpus_per_trial},
    )
    tuner = tune.Tuner(
        trainable,
        param_space=param_space(spec, tune),
        tune_config=tune.TuneConfig(metric=METRIC, mode="min", max_concurrent_trials=max_concurrent or None),
        run_config=tune.RunConfig(
            name=name, storage_path=storage_path or str(out / "ray_results"), verbose=verbose
        ),
    )
    grid = tuner.fit()
    trials = []
    for result in grid:
        row = {
            "config": {k: result.config[k] for k in ("seed", "reward", *spec.hyper)},
            "status": "error" if result.error else "ok",
            "error": None if result.error is None else str(result.error).splitlines()[0][:300],
            "metrics": {
                k: v
                for k, v in (result.metrics or {}).items()
                if k.startswith(("e/", "ratio/", "worst_ratio", "episodes_outside", "train_", "best_learned"))
            },
            "checkpoint": None if result.checkpoint is None else result.checkpoint.path,
        }
        trials.append(row)
    trials.sort(key=lambda r: r["metrics"].get(METRIC, math.inf))
    record = {
        "spec": dataclasses.asdict(spec),
        "episodes": [[p, s] for p, s in episodes],
        "baseline_summary": per_preset_summary(baseline, n_boot=spec.bootstrap),
        "baseline_seconds": round(baseline_s, 1),
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "cluster_cpus": ray.cluster_resources().get("CPU"),
        "trials": trials,
    }
    (out / "sweep_results.json").write_text(json.dumps(record, indent=1, default=_json_default))
    (out / "sweep_results.md").write_text(results_markdown(record))
    return record


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def results_markdown(record: dict[str, Any]) -> str:
    """The sweep's results table: one row per trial (best first), the median e of the better way of
    running its policy per preset, its worst ratio and the baselines' per-preset table."""
    spec = record["spec"]
    presets = list(record["baseline_summary"])
    hyper = list(spec["hyper"])
    cols = [
        "rank",
        "seed",
        "reward",
        *hyper,
        *(f"e {p}" for p in presets),
        "worst ratio",
        "outside",
        "train s",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for rank, t in enumerate(record["trials"], start=1):
        m, c = t["metrics"], t["config"]
        cells = [str(rank), str(c["seed"]), str(c["reward"]), *(json.dumps(c[h]) for h in hyper)]
        if t["status"] != "ok" or METRIC not in m:
            cells += ["–"] * len(presets) + [f"error: {t['error']}", "–", "–"]
        else:
            tag = m["best_learned"]
            cells += [f"{m[f'e/{p}/{tag}']:.2e}" for p in presets]
            cells += [
                f"{m[METRIC]:.2f} ({tag})",
                str(m[f"episodes_outside/{tag}"]),
                f"{m['train_wall_s']:.0f}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    n_ep = len(record["episodes"])
    lines += [
        "",
        f"{len(record['trials'])} trials, {spec['timesteps']} steps each; {n_ep} held-out episodes per trial "
        f"(seed base {spec['seed_base']}); wall time {record['wall_seconds']:.0f} s on "
        f"{record['cluster_cpus']} CPUs.  e: median final error per preset of the policy run the better way "
        "(sampled or mean action); worst ratio: the largest per-preset ratio to the best non-learned "
        "strategy.",
        "",
        "Non-learned strategies on the same episodes:",
        "",
        per_preset_table(record["baseline_summary"]),
    ]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- command line
def _kv(text: str, what: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"{what}: expected NAME=JSON, got {text!r}")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what}: the value of {key.strip()!r} is not JSON ({exc.msg})") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="freeflyer-sweep-excitation",
        description="Sweep excitation-policy training (seeds x hyper-parameters x reward variants) "
        "on Ray Tune.",
    )
    p.add_argument("--out", required=True, help="directory of sweep_results.md/.json (and the Tune storage)")
    p.add_argument("--config", default=None, help="JSON or YAML file with the keys of agents.sweep.SweepSpec")
    p.add_argument("--seeds", default=None, help="training seeds, comma separated (default 0)")
    p.add_argument("--timesteps", type=int, default=None, help="training steps per trial (default 1.2M)")
    p.add_argument("--n-envs", type=int, default=None, help="training envs per trial (default 8)")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=JSON",
        help="a swept hyper-parameter and its values, e.g. 'learning_rate=[3e-4, 1e-3]' (repeatable)",
    )
    p.add_argument(
        "--reward-variant",
        action="append",
        default=[],
        metavar="NAME=JSON",
        help="a reward variant: env kwargs for training, e.g. 'speed2={\"speed_weight\": 2}' (repeatable)",
    )
    p.add_argument("--env-kwargs", default=None, help="JSON env kwargs of training and evaluation")
    p.add_argument("--robots", type=int, default=None, help="held-out robots across presets")
    p.add_argument(
        "--robots-per-preset", type=int, default=None, help="held-out robots per preset (default 6)"
    )
    p.add_argument(
        "--seed-base", type=int, default=None, help=f"held-out seed base (default {HELD_OUT_SEED_BASE})"
    )
    p.add_argument("--name", default="excitation_sweep", help="Tune experiment name")
    p.add_argument("--address", default=None, help="Ray cluster to join (default: RAY_ADDRESS, else local)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs reserved per trial (default 1)")
    p.add_argument("--gpus-per-trial", type=float, default=0.0, help="GPUs reserved per trial (default 0)")
    p.add_argument("--max-concurrent", type=int, default=0, help="concurrent trials (default 0: no limit)")
    p.add_argument(
        "--storage-path", default=None, help="Tune storage (default OUT/ray_results; shared on a cluster)"
    )
    p.add_argument(
        "--runtime-env", default=None, help="JSON Ray runtime_env (e.g. a working_dir for a cluster)"
    )
    p.add_argument("--quiet", action="store_true", help="no Tune progress output")
    return p


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    data = load_config(args.config) if args.config else {}
    if args.seeds is not None:
        data["seeds"] = [int(s) for s in args.seeds.split(",") if s.strip()]
    for flag, key in (("timesteps", "timesteps"), ("n_envs", "n_envs"), ("seed_base", "seed_base")):
        if getattr(args, flag) is not None:
            data[key] = getattr(args, flag)
    if args.param:
        hyper = dict(data.get("hyper", {}))
        for text in args.param:
            k, v = _kv(text, "--param")
            hyper[k] = v if isinstance(v, list) else [v]
        data["hyper"] = hyper
    if args.reward_variant:
        data["reward_variants"] = dict(_kv(t, "--reward-variant") for t in args.reward_variant)
    if args.env_kwargs is not None:
        data["env_kwargs"] = json.loads(args.env_kwargs)
    if args.robots is not None:
        data["robots"], data["robots_per_preset"] = args.robots, None
    if args.robots_per_preset is not None:
        data["robots_per_preset"], data["robots"] = args.robots_per_preset, None
    return SweepSpec.from_mapping(data).validate()


def main(argv: list[str] | None = None) -> int:
    prog = "freeflyer-sweep-excitation"
    args = build_parser().parse_args(argv)
    try:
        import_ray()
    except RayMissing as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    try:
        spec = spec_from_args(args)
        runtime_env = json.loads(args.runtime_env) if args.runtime_env else None
        if args.cpus_per_trial <= 0 or args.gpus_per_trial < 0:
            raise ValueError("--cpus-per-trial must be > 0 and --gpus-per-trial >= 0")
        if args.num_cpus is not None and args.num_cpus < 1:
            raise ValueError("--num-cpus must be >= 1")
        if args.max_concurrent < 0:
            raise ValueError("--max-concurrent must be >= 0")
    except (OSError, json.JSONDecodeError, ValueError, TypeError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    ray, _ = import_ray()
    started = not ray.is_initialized()
    connect_ray(args.address, args.num_cpus, runtime_env)
    try:
        print(f"{spec.n_trials()} trials on {ray.cluster_resources().get('CPU')} CPUs", flush=True)
        record = run_sweep(
            spec,
            args.out,
            name=args.name,
            cpus_per_trial=args.cpus_per_trial,
            gpus_per_trial=args.gpus_per_trial,
            max_concurrent=args.max_concurrent,
            storage_path=args.storage_path,
            verbose=0 if args.quiet else 1,
        )
    finally:
        if started:
            ray.shutdown()
    print(results_markdown(record))
    print(f"wrote {Path(args.out) / 'sweep_results.md'} and sweep_results.json")
    return 0 if all(t["status"] == "ok" for t in record["trials"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
