"""Train an excitation policy on ``FreeFlyerExcitation-v0`` with stable-baselines3 PPO.

Why PPO (and not SAC).  The env is cheap to simulate (a fraction of a millisecond per step
including the estimator) and the training budget is wall-clock on a few CPU cores.  PPO spends
that budget on environment steps: one gradient pass per rollout of ``n_envs × n_steps`` samples,
so the run is env-bound (agents/README.md gives the shipped policy's training time).  SAC does a
gradient step per environment step (two critics and an actor, batch 256): on a CPU that is
several ms per step, i.e. far fewer environment steps in the same time, and its replay buffer
buys little when samples are this cheap.  PPO is also insensitive to the reward's scale (advantages are
normalised), works directly with SB3's vector envs, and its Gaussian policy's learned noise
turned out to be part of the excitation (see agents/README.md).

Usage (console script ``freeflyer-train-excitation`` once registered, meanwhile
``python -m agents.train``)::

    python -m agents.train --timesteps 1200000 --seed 0 --out runs/ppo_excitation

trains on the native vector env (``--vec native``, the default: the batched
:class:`~freeflyer_env.envs.excitation_vector.FreeFlyerExcitationVectorEnv` through
:class:`agents.vec_adapter.SB3VecEnvAdapter`, docs/vector_env.md; ``--vec dummy`` / ``subproc``:
SB3's vector envs of single envs, which also support pose noise and payloads).  The vector env
costs little more per step for 64 robots than for 8, so use many envs with it, e.g.
``--n-envs 64 --ppo-kwargs '{"n_steps": 64, "batch_size": 1024, "n_epochs": 5}'``
(``benchmarks/bench_excitation.py`` prints PPO's steps/s with that config).  It
writes ``DIR/policy.zip`` (the SB3 PPO model), ``DIR/config.json`` (every setting, the env
kwargs, the SB3 and torch versions, the command line, the wall time), ``DIR/progress.csv``
(timesteps, wall time, mean episode return and final error of the last episodes) and
``DIR/learning_curve.png`` (if matplotlib is installed).  TensorBoard is off unless
``--tensorboard DIR`` is given.  A progress line is printed (tqdm if installed).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from freeflyer_env import EXCITATION_ID

#: Hyper-parameters of the shipped policy (see agents/README.md).
DEFAULT_PPO: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.995,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
}
DEFAULT_NET_ARCH: list[int] = [64, 64]
#: Initial log standard deviation of the Gaussian policy: std 0.37 of the normalised action (the
#: SB3 default, std 1, makes the untrained robot drift out of the box or tumble within seconds).
DEFAULT_LOG_STD_INIT = -1.0
#: Env kwargs used in training (and by default in evaluation): the env's defaults.
DEFAULT_ENV_KWARGS: dict[str, Any] = {}


#: Vector env choices of :func:`make_vec_env` (``native``: the batched vector env through
#: :class:`agents.vec_adapter.SB3VecEnvAdapter`; ``dummy``/``subproc``: SB3's, one env each).
VEC_CHOICES = ("native", "dummy", "subproc")


def make_vec_env(n_envs: int, seed: int, env_kwargs: dict[str, Any], vec: str = "native"):
    """An SB3 vector env of ``FreeFlyerExcitation-v0`` with env i seeded with ``seed + i`` at its
    first reset: ``"native"`` the batched
    :class:`~freeflyer_env.envs.excitation_vector.FreeFlyerExcitationVectorEnv`
    (the same episodes, docs/vector_env.md#equivalence) through the SB3 adapter, ``"dummy"`` /
    ``"subproc"`` SB3's vector envs of ``Monitor``-wrapped single envs."""
    if vec not in VEC_CHOICES:
        raise ValueError(f"vec: expected one of {', '.join(VEC_CHOICES)}, got {vec!r}")
    if vec == "native":
        from agents.vec_adapter import SB3VecEnvAdapter
        from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv

        venv = SB3VecEnvAdapter(FreeFlyerExcitationVectorEnv(n_envs, **env_kwargs), info_keywords=("error",))
        venv.seed(seed)
        return venv
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

    cls = SubprocVecEnv if vec == "subproc" else DummyVecEnv
    return sb3_make_vec_env(
        FreeFlyerExcitationEnv,
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        vec_env_cls=cls,
        monitor_kwargs={"info_keywords": ("error",)},
    )


def _progress_callback(total: int, out_dir: Path, every: int = 10_000):
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """Progress bar (tqdm, else a line every ``every`` steps) and ``progress.csv``."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: deque[float] = deque(maxlen=100)
            self.errors: deque[float] = deque(maxlen=100)
            self.episodes = 0
            self.t0 = time.perf_counter()
            self.last = 0
            self.rows: list[dict[str, float]] = []
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="step", dynamic_ncols=True, mininterval=2.0)
            except ImportError:  # pragma: no cover - tqdm is a dependency of many things, not ours
                self.bar = None

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                ep = info.get("episode")
                if ep is not None:
                    self.episodes += 1
                    self.returns.append(float(ep["r"]))
                    self.errors.append(float(info.get("error", math.nan)))
            n = self.num_timesteps
            if n - self.last >= every or (n >= total > self.last):
                wall = time.perf_counter() - self.t0
                ret = float(np.mean(self.returns)) if self.returns else math.nan
                err = float(np.median(self.errors)) if self.errors else math.nan
                row = {
                    "timesteps": n,
                    "wall_s": wall,
                    "episodes": self.episodes,
                    "mean_return": ret,
                    "median_final_error": err,
                }
                self.rows.append(row)
                msg = f"return {ret:7.3f}  final error {err:.2e}  ({self.episodes} episodes)"
                if self.bar is not None:
                    self.bar.update(n - self.bar.n)
                    self.bar.set_postfix_str(msg)
                else:
                    rate = n / max(wall, 1e-9)
                    print(f"{n:>9d}/{total} steps  {wall:6.0f} s  {rate:6.0f} steps/s  {msg}", flush=True)
                self.last = n
                with open(out_dir / "progress.csv", "w", newline="") as fh:
                    w = csv.DictWriter(fh, fieldnames=list(row))
                    w.writeheader()
                    w.writerows(self.rows)
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return Progress()


def log_std_at(progress: float, log_std_init: float, log_std_final: float | None) -> float:
    """The exploration schedule: the Gaussian policy's log std after a fraction ``progress`` in
    [0, 1] of the training steps, linear from ``log_std_init`` to ``log_std_final`` (``None``: held at
    ``log_std_init``, PPO's own learned log std)."""
    if log_std_final is None:
        return float(log_std_init)
    f = min(1.0, max(0.0, float(progress)))
    return float(log_std_init) + (float(log_std_final) - float(log_std_init)) * f


def check_log_std(value: Any, name: str) -> float:
    """A log std as a finite float in [−10, 2] (σ from 4.5e-5 to 7.4 in action units); ``ValueError``
    otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name}: expected a number in [-10, 2], got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and -10.0 <= v <= 2.0):
        raise ValueError(f"{name}: expected a number in [-10, 2], got {value!r}")
    return v


def _log_std_schedule_callback(total: int, log_std_init: float, log_std_final: float):
    """Sets the policy's log std (no longer learned) by :func:`log_std_at` at every rollout's start,
    and to ``log_std_final`` when training ends (the saved policy's)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class LogStdSchedule(BaseCallback):
        def _on_training_start(self) -> None:
            self.model.policy.log_std.requires_grad_(False)
            self._set(0.0)

        def _set(self, progress: float) -> None:
            self.model.policy.log_std.data.fill_(log_std_at(progress, log_std_init, log_std_final))

        def _on_rollout_start(self) -> None:
            self._set(self.model.num_timesteps / total)

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            self._set(1.0)

    return LogStdSchedule()


def plot_learning_curve(progress_csv: Path, out_png: Path) -> bool:
    """Mean episode return and median final error against timesteps; False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    with open(progress_csv) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return False
    t = np.array([float(r["timesteps"]) for r in rows])
    ret = np.array([float(r["mean_return"]) for r in rows])
    err = np.array([float(r["median_final_error"]) for r in rows])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    a1.plot(t, ret)
    a1.set_yscale("symlog", linthresh=1.0)
    a1.set_ylabel("mean episode return (last 100)")
    a1.grid(True, alpha=0.3)
    a2.semilogy(t, err)
    a2.set_ylabel("median final error (last 100)")
    a2.set_xlabel("timesteps")
    a2.grid(True, which="both", alpha=0.3)
    fig.suptitle("PPO on FreeFlyerExcitation-v0")
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return True


def train(
    out_dir: str | Path,
    timesteps: int = 1_200_000,
    seed: int = 0,
    n_envs: int = 8,
    vec: str = "native",
    env_kwargs: dict[str, Any] | None = None,
    ppo_kwargs: dict[str, Any] | None = None,
    net_arch: list[int] | None = None,
    tensorboard: str | None = None,
    progress_every: int = 10_000,
    torch_threads: int = 1,
    log_std_init: float = DEFAULT_LOG_STD_INIT,
    log_std_final: float | None = None,
    argv: list[str] | None = None,
    make_venv: Callable[[int, int, dict[str, Any], str], Any] | None = None,
    extra_config: dict[str, Any] | None = None,
    command: str = "python -m agents.train",
):
    """Train PPO; save ``policy.zip``, ``config.json``, ``progress.csv`` (and the curve) in ``out_dir``.

    Returns the trained model.  Training robots come from the envs' seeds ``seed … seed+n_envs−1``
    (evaluation uses seeds from :data:`agents.evaluate.HELD_OUT_SEED_BASE`, disjoint).
    ``make_venv(n_envs, seed, env_kwargs, vec)`` replaces :func:`make_vec_env` (e.g. wrapped envs,
    :func:`agents.residual.train_residual`); ``extra_config`` is merged into ``config.json`` and
    ``command`` names the entry point there.  ``log_std_final`` anneals the exploration: the
    policy's log std is no longer learned but set linearly from ``log_std_init`` to it over the
    run (:func:`log_std_at`; docs/sweeps.md#the-exploration-schedule).
    """
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO

    if timesteps < 1:
        raise ValueError(f"timesteps: expected a positive integer, got {timesteps!r}")
    if n_envs < 1:
        raise ValueError(f"n_envs: expected a positive integer, got {n_envs!r}")
    if vec not in VEC_CHOICES:
        raise ValueError(f"vec: expected one of {', '.join(VEC_CHOICES)}, got {vec!r}")
    log_std_init = check_log_std(log_std_init, "log_std_init")
    if log_std_final is not None:
        log_std_final = check_log_std(log_std_final, "log_std_final")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(torch_threads)
    env_kwargs = dict(DEFAULT_ENV_KWARGS if env_kwargs is None else env_kwargs)
    ppo = {**DEFAULT_PPO, **(ppo_kwargs or {})}
    arch = list(DEFAULT_NET_ARCH if net_arch is None else net_arch)
    config = {
        "algorithm": "PPO",
        "env_id": EXCITATION_ID,
        "env_kwargs": env_kwargs,
        "timesteps": int(timesteps),
        "seed": int(seed),
        "n_envs": int(n_envs),
        "vec": vec,
        "ppo": ppo,
        "policy": "MlpPolicy",
        "net_arch": arch,
        "activation": "tanh",
        "log_std_init": log_std_init,
        "log_std_final": log_std_final,
        "torch_threads": torch_threads,
        "versions": {
            "python": platform.python_version(),
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "numpy": np.__version__,
        },
        "command": " ".join([command, *(argv if argv is not None else [])]),
        **(extra_config or {}),
    }
    venv = (make_vec_env if make_venv is None else make_venv)(n_envs, seed, env_kwargs, vec)
    model = PPO(
        "MlpPolicy",
        venv,
        seed=seed,
        verbose=0,
        tensorboard_log=tensorboard,
        policy_kwargs={"net_arch": arch, "activation_fn": torch.nn.Tanh, "log_std_init": log_std_init},
        device="cpu",
        **ppo,
    )
    callback = _progress_callback(int(timesteps), out, progress_every)
    if log_std_final is not None:
        from stable_baselines3.common.callbacks import CallbackList

        schedule = _log_std_schedule_callback(int(timesteps), log_std_init, log_std_final)
        callback = CallbackList([callback, schedule])
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(timesteps), callback=callback)
    wall = time.perf_counter() - t0
    venv.close()
    model.save(out / "policy.zip")
    config["wall_time_s"] = round(wall, 1)
    config["steps_per_s"] = round(model.num_timesteps / wall, 1)
    with open(out / "config.json", "w") as fh:
        json.dump(config, fh, indent=2)
    if (out / "progress.csv").exists():
        plot_learning_curve(out / "progress.csv", out / "learning_curve.png")
    return model


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="freeflyer-train-excitation",
        description="Train a PPO excitation policy on FreeFlyerExcitation-v0 (stable-baselines3).",
    )
    p.add_argument("--out", required=True, help="output directory (policy.zip, config.json, progress.csv)")
    p.add_argument(
        "--timesteps",
        type=int,
        default=1_200_000,
        help="environment steps (default 1.2M, as the shipped policy)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of PPO and of the training envs (default 0)")
    p.add_argument("--n-envs", type=int, default=8, help="parallel envs (default 8)")
    p.add_argument(
        "--vec",
        choices=VEC_CHOICES,
        default="native",
        help="vector env: the batched native env (default), SB3's in-process or one process per env",
    )
    p.add_argument(
        "--env-kwargs", default="{}", help="JSON object of FreeFlyerExcitation-v0 keyword arguments"
    )
    p.add_argument("--ppo-kwargs", default="{}", help="JSON object overriding PPO hyper-parameters")
    p.add_argument(
        "--net-arch",
        default=",".join(map(str, DEFAULT_NET_ARCH)),
        help="hidden layer sizes, comma separated (default 64,64)",
    )
    p.add_argument("--tensorboard", default=None, help="TensorBoard log directory (off by default)")
    p.add_argument("--progress-every", type=int, default=10_000, help="progress/CSV interval in steps")
    return p


def main(argv: list[str] | None = None) -> int:
    args_list = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(args_list)
    try:
        env_kwargs = json.loads(args.env_kwargs)
        ppo_kwargs = json.loads(args.ppo_kwargs)
        net_arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
    except (json.JSONDecodeError, ValueError) as exc:
        print(f"freeflyer-train-excitation: bad argument: {exc}", file=sys.stderr)
        return 2
    if not isinstance(env_kwargs, dict) or not isinstance(ppo_kwargs, dict):
        print("freeflyer-train-excitation: --env-kwargs/--ppo-kwargs must be JSON objects", file=sys.stderr)
        return 2
    try:
        train(
            args.out,
            timesteps=args.timesteps,
            seed=args.seed,
            n_envs=args.n_envs,
            vec=args.vec,
            env_kwargs=env_kwargs,
            ppo_kwargs=ppo_kwargs,
            net_arch=net_arch,
            tensorboard=args.tensorboard,
            progress_every=args.progress_every,
            argv=args_list,
        )
    except ValueError as exc:
        print(f"freeflyer-train-excitation: {exc}", file=sys.stderr)
        return 2
    print(f"saved {Path(args.out) / 'policy.zip'} and config.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
