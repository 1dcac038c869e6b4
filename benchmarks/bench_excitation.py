"""Throughput of FreeFlyerExcitation-v0: single env old vs new, the native vector env, PPO on it.

    .venv/bin/python benchmarks/bench_excitation.py [--old-root /path/to/old/checkout]
        [--episodes 3] [--repeats 3] [--vector-steps 200] [--ppo-steps 16384] [--skip-ppo]
        [--skip-single] [--backends numba,numpy] [--skip-compile] [--clock wall|cpu]

Prints, from ONE run (the machine's load changes between runs, so ratios are only meaningful
within one):

* single env (``gymnasium.make``, wrappers included) under two conditions (:data:`CONDITIONS`:
  the old bench's, robots around "paper" under the seed paper's multisine; and the default
  settings under the shipped policy's stochastic actions, as in training), no termination: median
  µs/step and steps/s of this tree on each of ``--backends`` (the compiled step and the Python
  step, docs/vector_env.md#the-single-env-on-the-compiled-kernels) and, with ``--old-root``, of
  another checkout measured in a subprocess with that checkout first on PYTHONPATH (the file it
  imported the env from is printed and checked), replaying the same recorded actions; old and new
  are interleaved (``--repeats`` rounds, medians);
* the native vector env's env-steps/s at 1, 4, 16 and 64 robots (noisy multisine actions), for
  each of ``--backends`` (the numba kernels and the numpy path, docs/vector_env.md#the-numba-accelerator),
  with ``--old-root`` old and new interleaved (subprocess for the old checkout, ``--repeats``
  rounds, medians; the backends are interleaved too);
* the numba kernels' one-off cost per process: compiling them into an empty cache, then loading
  them from that cache (fresh subprocesses with ``NUMBA_CACHE_DIR`` set to a temporary directory);
* PPO's training steps/s on the SB3 adapter of the native vector env, for each of ``--backends``
  (the config is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: The single-env conditions: the old bench's (the seed paper's multisine of the main robot on
#: robots drawn around "paper", no termination) and the training one (defaults: all five presets,
#: the shipped policy's stochastic actions, recorded once and replayed open loop).
CONDITIONS = ("paper multisine, robots='paper'", "shipped policy (stochastic), defaults")


def _actions(condition: int, episodes: int, steps: int = 400) -> np.ndarray:
    from adaptive.signals import paper_excitation

    if condition == 0:
        a = (paper_excitation(steps, 0.05) / np.array([2.0, 2, 2, 3, 3, 3])).astype(np.float32)
        return np.broadcast_to(a, (episodes, steps, 6))
    import torch
    from stable_baselines3 import PPO

    from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

    torch.set_num_threads(1)
    policy = Path(__file__).resolve().parents[1] / "agents" / "policies" / "ppo_excitation.zip"
    model = PPO.load(str(policy), device="cpu")
    env = FreeFlyerExcitationEnv(max_position_error=float("inf"), max_angular_velocity=float("inf"))
    out = np.zeros((episodes, steps, 6), dtype=np.float32)
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        for k in range(steps):
            out[ep, k] = model.predict(obs, deterministic=False)[0]
            obs, *_ = env.step(out[ep, k])
    return out


def single_env_us(condition: int, actions_file: str, backend: str | None = None) -> float:
    """Median wall time per step [µs] of ``gymnasium.make("FreeFlyerExcitation-v0", ...)`` (its
    wrappers included) replaying the actions (episodes, steps, 6) of ``actions_file`` (episode e
    with seed e), after one warm-up step (the compiled step loads its kernels there); ``backend``
    None: the env's default (a checkout without the argument is measured so)."""
    import gymnasium as gym

    import freeflyer_env  # noqa: F401  (registers the env)

    kw: dict = {"max_position_error": float("inf"), "max_angular_velocity": float("inf")}
    if condition == 0:
        kw["robots"] = "paper"
    if backend is not None:
        kw["backend"] = backend
    env = gym.make("FreeFlyerExcitation-v0", **kw)
    actions = np.load(actions_file)
    env.reset(seed=0)
    env.step(actions[0, 0])
    times = []
    for ep, episode in enumerate(actions):
        env.reset(seed=ep)
        t0 = time.perf_counter()
        for a in episode:
            env.step(a)
        times.append((time.perf_counter() - t0) / len(episode))
    return 1e6 * float(np.median(times))


def old_single_env_us(root: str, condition: int, actions_file: str) -> tuple[float, str]:
    """:func:`single_env_us` in a subprocess that imports the package from ``root``; also the file
    the subprocess imported the env from (to check that it is ``root``'s)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    here = str(Path(__file__).resolve().parent)
    code = (
        f"import sys, json; sys.path.insert(0, {here!r}); from bench_excitation import single_env_us; "
        f"us = single_env_us({condition}, {actions_file!r}); "
        "import freeflyer_env.envs.excitation as m; print(json.dumps([us, m.__file__]))"
    )
    # cwd=root: ``python -c`` puts the working directory first on sys.path, ahead of PYTHONPATH
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=str(root), capture_output=True, text=True, check=True
    )
    us, source = json.loads(out.stdout.strip().splitlines()[-1])
    if not Path(source).resolve().is_relative_to(Path(root).resolve()):
        raise RuntimeError(f"old root {root}: the subprocess imported the env from {source}")
    return float(us), source


#: The clocks of the vector-env measurement: wall time, or this process's CPU time (less sensitive
#: to other processes on a loaded machine; the env is single-threaded).
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def vector_env_steps_per_s(
    n_envs: int, n_steps: int, backend: str | None = None, clock: str = "wall"
) -> float:
    """Env-steps/s of the native vector env with ``n_envs`` robots (defaults) over ``n_steps``
    vector steps of noisy multisine actions (after a warm-up of 10 steps), per second of ``clock``
    (:data:`CLOCKS`); ``backend`` None: the env's default (a checkout without the argument is
    measured so)."""
    from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv

    venv = (
        FreeFlyerExcitationVectorEnv(n_envs)
        if backend is None
        else FreeFlyerExcitationVectorEnv(n_envs, backend=backend)
    )
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    k = np.arange(n_steps + 10)[:, None, None]
    f = np.arange(1, 7)[None, None, :] * (1.0 + 0.05 * np.arange(n_envs)[None, :, None])
    actions = np.clip(0.3 * np.sin(0.2 * k * f) + 0.05 * rng.standard_normal((len(k), n_envs, 6)), -1, 1)
    for a in actions[:10]:
        venv.step(a)
    now = CLOCKS[clock]
    t0 = now()
    for a in actions[10:]:
        venv.step(a)
    return n_envs * n_steps / (now() - t0)


def old_vector_env_steps_per_s(root: str, n_envs: int, n_steps: int, clock: str = "wall") -> float:
    """:func:`vector_env_steps_per_s` in a subprocess that imports the package from ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    here = str(Path(__file__).resolve().parent)
    code = (
        f"import sys, json; sys.path.insert(0, {here!r}); "
        "from bench_excitation import vector_env_steps_per_s; "
        f"print(json.dumps(vector_env_steps_per_s({n_envs}, {n_steps}, None, {clock!r})))"
    )
    # cwd=root: ``python -c`` puts the working directory first on sys.path, ahead of PYTHONPATH
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=str(root), capture_output=True, text=True, check=True
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


#: The first two steps of the vector env (16 robots) and of the single env, in a fresh process.
_FIRST_STEPS = {
    "vector": (
        "from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv as V; "
        "import numpy as np; v = V(16, backend=sys.argv[1]); v.reset(seed=0); a = np.zeros((16, 6)); "
    ),
    "single": (
        "from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv as E; "
        "import numpy as np; v = E(backend=sys.argv[1]); v.reset(seed=0); a = np.zeros(6); "
    ),
}


def compile_seconds(which: str = "vector") -> tuple[float, float]:
    """``(cold, cached)``: the numba path's one-off cost per process [s]: the time from importing
    the vector env (``which="vector"``, 16 robots) or the single env (``"single"``) to the end of
    its first step minus the second step's, in a fresh process with an empty numba cache (numba
    imported, the kernels compiled), then in another that loads that cache, each minus the same
    time of the numpy backend (imports of the rest)."""
    import tempfile

    code = (
        "import sys, time; t0 = time.perf_counter(); " + _FIRST_STEPS[which] + "v.step(a); "
        "t1 = time.perf_counter(); v.step(a); t2 = time.perf_counter(); print((t1 - t0) - (t2 - t1))"
    )
    root = str(Path(__file__).resolve().parents[1])
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": root}
        for backend in ("numpy", "numba", "numba"):
            res = subprocess.run(
                [sys.executable, "-c", code, backend],
                env=env,
                cwd=root,
                capture_output=True,
                text=True,
                check=True,
            )
            out.append(float(res.stdout.strip().splitlines()[-1]))
    return out[1] - out[0], out[2] - out[0]


#: PPO configuration of the throughput measurement (the training defaults' network and learning
#: rate; larger rollouts and mini-batches than the single-env defaults, for the vector env).
PPO_BENCH = {"n_envs": 64, "n_steps": 64, "batch_size": 1024, "n_epochs": 5, "net_arch": [64, 64]}


def ppo_steps_per_s(total: int, config: dict) -> float:
    """Training steps/s of SB3 PPO on the adapter of the native vector env (one torch thread)."""
    import torch
    from stable_baselines3 import PPO

    from agents.train import DEFAULT_LOG_STD_INIT, DEFAULT_PPO, make_vec_env

    torch.set_num_threads(1)
    venv = make_vec_env(config["n_envs"], 0, {}, vec="native")
    ppo = {**DEFAULT_PPO, "n_steps": config["n_steps"], "batch_size": config["batch_size"]}
    ppo["n_epochs"] = config["n_epochs"]
    model = PPO(
        "MlpPolicy",
        venv,
        seed=0,
        device="cpu",
        policy_kwargs={
            "net_arch": config["net_arch"],
            "activation_fn": torch.nn.Tanh,
            "log_std_init": DEFAULT_LOG_STD_INIT,
        },
        **ppo,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=total)
    rate = model.num_timesteps / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--old-root", default=None, help="another checkout to time the single env of (subprocess)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--vector-steps", type=int, default=200)
    p.add_argument("--ppo-steps", type=int, default=16384)
    p.add_argument("--skip-ppo", action="store_true")
    p.add_argument("--skip-single", action="store_true", help="only the vector env (and PPO)")
    p.add_argument(
        "--backends", default="numba,numpy", help="comma-separated backends of both envs (numba, numpy)"
    )
    p.add_argument("--skip-compile", action="store_true", help="skip the numba compile-time measurement")
    p.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="vector env: wall or CPU time")
    args = p.parse_args()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        backends_single = [b.strip() for b in args.backends.split(",") if b.strip()]
        for c, name in enumerate(() if args.skip_single else CONDITIONS):
            path = str(Path(tmp) / f"actions{c}.npy")
            np.save(path, _actions(c, args.episodes))
            new: dict[str, list[float]] = {b: [] for b in backends_single}
            old, source = [], ""
            for _ in range(args.repeats):
                if args.old_root:
                    us, source = old_single_env_us(args.old_root, c, path)
                    old.append(us)
                for b in backends_single:
                    new[b].append(single_env_us(c, path, b))
            print(f"FreeFlyerExcitation-v0 (gym.make), {name} (median of interleaved repeats)")
            old_us = statistics.median(old) if old else None
            if old:
                print(
                    f"  old root        {old_us:7.0f} us/step  {1e6 / old_us:8.0f} steps/s",
                    [round(x) for x in old],
                    f"(imported from {source})",
                )
            for b in backends_single:
                new_us = statistics.median(new[b])
                line = f"  this tree {b:5s} {new_us:7.1f} us/step  {1e6 / new_us:8.0f} steps/s"
                if old_us is not None:
                    line += f"  speed-up {old_us / new_us:6.2f}x"
                print(line, [round(x) for x in new[b]])
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    for b in backends:
        vector_env_steps_per_s(1, 2, b)  # (compile or load the kernels before timing)
    print(
        f"Native vector env (gymnasium.make_vec), env-steps per {args.clock} second "
        "(median of interleaved repeats)"
    )
    old_vector = args.old_root and (Path(args.old_root) / "freeflyer_env/envs/excitation_vector.py").exists()
    if args.old_root and not old_vector:
        print(f"  (the old root {args.old_root} has no native vector env: this tree only)")
    for n in (1, 4, 16, 64):
        rates: dict[str, list[float]] = {b: [] for b in backends}
        old_r = []
        for _ in range(args.repeats):
            if old_vector:
                old_r.append(old_vector_env_steps_per_s(args.old_root, n, args.vector_steps, args.clock))
            for b in backends:
                rates[b].append(vector_env_steps_per_s(n, args.vector_steps, b, args.clock))
        line = f"  {n:3d} robots"
        for b in backends:
            rate = statistics.median(rates[b])
            line += f"  {b} {rate:8.0f} env-steps/s ({1e6 * n / rate:5.0f} us/step)"
        if len(backends) == 2:
            med = [statistics.median(rates[b]) for b in backends]
            line += f"  {backends[0]}/{backends[1]} {med[0] / med[1]:5.2f}x"
        if old_r:
            old_rate = statistics.median(old_r)
            line += f"  old root {old_rate:8.0f} env-steps/s"
            line += "".join(f"  {b}/old {statistics.median(rates[b]) / old_rate:5.2f}x" for b in backends)
        print(line)
    if "numba" in backends and not args.skip_compile:
        for which in ("vector", "single"):
            cold, cached = compile_seconds(which)
            print(
                f"numba path of the {which} env, once per process: {cold:.1f} s with an empty cache "
                f"(import and compile), {cached:.2f} s from the cache (differences of process "
                "start-ups: about +-1 s of noise)"
            )
    if not args.skip_ppo:
        print(f"PPO on the native vector env (SB3 adapter), {PPO_BENCH}, 1 torch thread")
        for b in backends:  # (make_vec_env builds the env with backend "auto": the variable chooses)
            saved = os.environ.get("FREEFLYER_BACKEND")
            os.environ["FREEFLYER_BACKEND"] = b
            try:
                rate = ppo_steps_per_s(args.ppo_steps, PPO_BENCH)
            finally:
                if saved is None:
                    os.environ.pop("FREEFLYER_BACKEND")
                else:
                    os.environ["FREEFLYER_BACKEND"] = saved
            print(f"  {b:5s} {rate:9.0f} training steps/s over {args.ppo_steps} steps")


if __name__ == "__main__":
    main()
