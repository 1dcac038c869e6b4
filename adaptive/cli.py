"""``freeflyer-estimate``: estimate a free-flyer's inertial parameters from a robot log (CSV or ROS bag).

Contract: docs/contracts.md#freeflyer-estimate (options, JSON keys, trace columns, exit status);
the log formats are docs/contracts.md#robot-logs (:mod:`adaptive.logs`, :mod:`adaptive.bags`).
Exit status 0 on success, 2 on bad input (a missing or unreadable file or bag, a log breaking a
rule of the log format, a missing or undecodable topic, streams that do not overlap, a bad option
value, ``--method fd`` without twist columns, ``--method fd`` with ``--smooth N``) with one line on
stderr and no traceback.

Besides the contract's JSON keys the object has ``"status"`` (the final :class:`Status` value, e.g.
``"insufficient_excitation"``; ``"estimate"`` is then the prior or null), ``"n_rows"``, ``"t0"`` /
``"t0_ns"`` (the first sample's time in the log's clock) and ``"gaps"`` (``[t_start, t_end]`` of
every interval without data).  Times are seconds since the first sample.  ``"changes"`` lists the
times [s] at which ``--detect-changes`` confirmed a parameter change (detection times; the change
itself lies up to 0.2 s earlier, plus ``window // 2`` samples with pose smoothing).
``--smooth auto`` (default) smooths only noisy poses (see :mod:`adaptive.estimator`); with
smoothing the estimates lag the log by ``window // 2`` samples.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, NoReturn

import numpy as np

from adaptive.bags import TIME_SOURCES, is_bag, read_bag, torque_about_B
from adaptive.consistent_solve import wrench_unexcited
from adaptive.estimator import METHODS, EstimationRun, estimate_from_log
from adaptive.export import EXPORT_SUFFIXES, export_estimate
from adaptive.inertia import inertia_to_vector6
from adaptive.logs import RobotLog, read_log_csv
from adaptive.results import EstimateResult, Status
from adaptive.smoothing import MAX_WINDOW

__all__ = ["TRACE_COLUMNS", "main"]

PROG = "freeflyer-estimate"
#: Columns of ``--trace`` (contract 4.2); the parameter cells are empty while there is no estimate.
TRACE_COLUMNS = ("t", "mass", "com_x", "com_y", "com_z", "Jxx", "Jyy", "Jzz", "Jxy", "Jxz", "Jyz", "status")


class BadInput(Exception):
    """A user error: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise BadInput(f"{message} (see {PROG} --help)")


def _forgetting(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not (0.0 < value <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a factor lambda in (0, 1], got {text!r}")
    return value


def _smooth(text: str) -> str | int:
    t = text.strip().lower()
    if t in ("auto", "none"):
        return t
    try:
        n = int(t)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected auto, none or an odd window length N >= 5, got {text!r}"
        ) from None
    if n < 5 or n % 2 == 0:
        raise argparse.ArgumentTypeError(f"expected an odd window length N >= 5, got {text!r}")
    if n > MAX_WINDOW:
        raise argparse.ArgumentTypeError(
            f"expected an odd window length N of at most {MAX_WINDOW} samples (the smoothing bound, "
            f"docs/smoothing.md#window-bound), got {text!r}"
        )
    return n


def _instruments(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a lag of at least 4 blocks, got {text!r}") from None
    if value < 4:
        raise argparse.ArgumentTypeError(f"expected a lag of at least 4 blocks, got {text!r}")
    return value


def _torque_about(text: str) -> str | tuple[float, float, float]:
    t = text.strip()
    if t in ("B", "configured-com"):
        return t
    parts = t.split(",")
    try:
        values = tuple(float(x) for x in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"expected B, configured-com or a point x,y,z [m] in body axes from B, got {text!r}"
        )
    return values  # type: ignore[return-value]


def _export(text: str) -> str:
    if not text.lower().endswith(EXPORT_SUFFIXES):
        raise argparse.ArgumentTypeError(f"expected a file name ending in .yaml, .yml or .urdf, got {text!r}")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description=(
            "Estimate mass, CoM offset and inertia (about the body frame B) of a free-flying robot from a "
            "log of poses and commanded body wrenches: a CSV (t,px,py,pz,qw,qx,qy,qz,[wx,wy,wz,vx,vy,vz,]"
            "tx,ty,tz,fx,fy,fz; each wrench held until the next row; empty pose or wrench fields make a "
            "merged asynchronous log) or a ROS 1 .bag, ROS 2 bag directory or .mcap file."
        ),
    )
    parser.add_argument("log", metavar="LOG", help="robot log: CSV or ROS bag (docs/contracts.md#robot-logs)")
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="dqvi4",
        help="regressor: dqvi4 (default; Richardson DQVI where every step is uniform within 1e-4, the "
        "step-ratio fourth-order rows elsewhere, measured more accurate than variable-step DQVI in every "
        "timing), dqvi (the paper's, variable-step on irregular logs), fd (forward differences of logged "
        "twists, each step's own h)",
    )
    parser.add_argument(
        "--no-consistency",
        dest="consistency",
        action="store_false",
        help="return the unconstrained least-squares fit (may be physically inconsistent)",
    )
    parser.add_argument(
        "--forgetting",
        metavar="LAMBDA",
        type=_forgetting,
        default=1.0,
        help="exponential forgetting factor in (0, 1] (default 1: no forgetting)",
    )
    parser.add_argument(
        "--detect-changes",
        action="store_true",
        help="detect parameter changes (payload grasps/releases) from the residuals and restart the fit; "
        "the times are reported (JSON 'changes')",
    )
    parser.add_argument(
        "--smooth",
        type=_smooth,
        default="auto",
        metavar="auto|none|N",
        help="pose smoothing: auto (default: smooth only noisy poses, window chosen from the observed noise "
        "and motion), none, or an odd window N >= 5 (estimates lag by N//2 samples)",
    )
    parser.add_argument(
        "--instruments",
        type=_instruments,
        default=None,
        metavar="L",
        help="instrumental-variable fit with the regressor L (>= 4) blocks earlier as instrument, for "
        "logs whose applied wrench is noisier than the commanded one (actuation noise biases least "
        "squares on light robots)",
    )
    bags = parser.add_argument_group("ROS bags")
    bags.add_argument(
        "--pose-topic", metavar="TOPIC", help="pose topic (default: /gnc/ekf, else the only pose topic)"
    )
    bags.add_argument(
        "--wrench-topic",
        metavar="TOPIC",
        help="commanded wrench topic (default: /gnc/ctl/command, else the only wrench topic)",
    )
    bags.add_argument(
        "--inertia-topic",
        metavar="TOPIC",
        help="configured inertia (geometry_msgs/InertiaStamped) for --torque-about configured-com "
        "(default /mob/inertia)",
    )
    bags.add_argument(
        "--torque-about",
        type=_torque_about,
        default=None,
        metavar="B|configured-com|x,y,z",
        help="the point the logged torque is about: B, the configured CoM of the inertia topic (default "
        "for Astrobee bags), or a point x,y,z [m] in body axes from B (also for CSV logs)",
    )
    bags.add_argument(
        "--time",
        choices=TIME_SOURCES,
        default="header",
        help="stamps from the message header (default) or the record time",
    )
    parser.add_argument("--trace", metavar="OUT.csv", help="write the per-step estimate to OUT.csv")
    parser.add_argument(
        "--export",
        metavar="OUT.yaml|OUT.urdf",
        type=_export,
        action="append",
        default=[],
        help="write the estimate as YAML (with standard errors) or as a URDF <inertial> block; repeatable",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return parser


def _estimate_dict(run: EstimationRun) -> dict[str, Any] | None:
    params = run.final.params if _usable(run.final.pi) else None
    return None if params is None else params.to_dict()


def _usable(pi: Any) -> bool:
    """An estimate that can be printed: finite entries and a positive mass (what every consistent
    or data-determined estimate has; anything else is written as "no estimate", never as NaN)."""
    return pi is not None and bool(np.isfinite(pi).all()) and float(pi[9]) > 0.0


def _without_estimate(res: EstimateResult) -> EstimateResult:
    """``res`` with no parameters; a converged / solver-failure status becomes insufficient_excitation."""
    status = res.status
    if status in (Status.CONVERGED, Status.SOLVER_FAILURE):
        status = Status.INSUFFICIENT_EXCITATION
    return replace(res, pi=None, status=status, from_data=False, R=None, constraint_active=False)


def _unexcited_run(run: EstimationRun, log: RobotLog) -> tuple[EstimationRun, list[str]]:
    """The run without estimates when the log's commanded wrench cannot excite the fit
    (:func:`~adaptive.consistent_solve.wrench_unexcited`, docs/estimation.md#identifiability-from-the-data),
    and the warning; else the run unchanged and no warning."""
    commands = log.wrenches if log.synchronous else log.command_wrenches
    reason = wrench_unexcited(commands)
    if reason is None:
        return run, []
    warning = (
        f"no estimate: the commanded wrench columns are {reason} over the whole log, which cannot "
        "determine the inertial parameters (were the commands logged?); status insufficient_excitation"
    )
    trace = [_without_estimate(r) if r.pi is not None else r for r in run.trace]
    final = _without_estimate(run.final) if run.final.pi is not None else run.final
    return replace(run, final=final, trace=trace), [warning]


def _final_warnings(run: EstimationRun) -> list[str]:
    """A line on a final fit that is not usable (so that the status is never left unexplained)."""
    final = run.final
    if final.status is not Status.INSUFFICIENT_EXCITATION:
        return []
    kept = "the last good estimate is shown" if _usable(final.pi) else "there is no estimate"
    return [
        "the data do not determine the parameters at the end of the log (insufficient excitation: "
        "rank-deficient motion, or a least-squares mass within its standard error of zero; see "
        f"docs/estimation.md#identifiability-from-the-data): {kept}"
    ]


def _result_json(run: EstimationRun, log: RobotLog, warnings: list[str]) -> dict[str, Any]:
    final = run.final
    return {
        "method": run.method,
        "n_samples": log.n_samples,
        "h": run.h,
        "estimate": _estimate_dict(run),
        "physically_consistent": bool(final.physically_consistent),
        "changes": [c.t_detected for c in run.changes],
        "warnings": warnings,
        "status": final.status.value,
        "n_rows": final.n_rows,
        "t0": log.t0,
        "t0_ns": log.t0_ns,
        "gaps": [[float(a), float(b)] for a, b in _gaps(run, log)],
    }


def _with_outliers(out: dict[str, Any], run: EstimationRun) -> dict[str, Any]:
    """The additive key ``outliers`` (times [s] of the outlier samples), when there are any."""
    outliers = getattr(run, "outliers", [])
    if outliers:
        out["outliers"] = [float(t) for t, _ in outliers]
    return out


def _gaps(run: EstimationRun, log: RobotLog) -> list[tuple[float, float]]:
    """The gaps no row crosses: the estimator's when it reports them, else the log's."""
    gaps = getattr(run, "gaps", None)
    return list(log.gaps) if gaps is None else list(gaps)


def _log_warnings(log: RobotLog, run: EstimationRun) -> list[str]:
    """The reader's notes, and one line on the gaps unless the estimator's warnings list them."""
    out = list(log.warnings)
    if log.gaps and getattr(run, "gaps", None) is None:
        kind = "missing rows" if log.synchronous else "pose outages"
        shown = ", ".join(f"{a:.6g}-{b:.6g} s" for a, b in log.gaps[:5])
        more = f" and {len(log.gaps) - 5} more" if len(log.gaps) > 5 else ""
        out.append(f"{len(log.gaps)} gap(s) without data ({kind}): {shown}{more}")
    return out


def _write_trace(path: str, run: EstimationRun) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(TRACE_COLUMNS)
        for res in run.trace:
            if not _usable(res.pi):
                cells = [""] * 10
            else:
                pi = res.pi
                cells = [repr(float(x)) for x in [pi[9], *(pi[6:9] / pi[9]), *pi[:6]]]
            writer.writerow([repr(float(res.t)), *cells, res.status.value])


def _smoothing_note(run: EstimationRun, smooth: str | int) -> str:
    if smooth == "auto":
        w = run.smoothing_window
        return f" (chose {'none' if w is None else f'window {w}'})" if run.method != "fd" else " (fd: none)"
    return ""


def _table(
    run: EstimationRun,
    source: str,
    n_samples: int,
    smooth: str | int,
    consistency: bool,
    detect_changes: bool,
    warnings: list[str],
) -> str:
    final = run.final
    params = final.params if _usable(final.pi) else None
    lines = [
        f"{source}: {n_samples} samples, h = {run.h:.6g} s (median step), method {run.method}, "
        f"consistency {'on' if consistency else 'off'}, smoothing {smooth}" + _smoothing_note(run, smooth),
        f"status: {final.status.value} ({final.n_rows} rows, rss {final.rss:.3g})",
    ]
    if params is None:
        lines.append("estimate: none (the data never determined the parameters and there is no prior)")
    else:
        if not final.from_data:
            lines.append("estimate: the last good estimate / prior (the final fit was not usable)")
        com = params.com_B
        j6 = inertia_to_vector6(params.inertia_B)
        lines += [
            f"  mass       [kg]     {params.mass:12.6g}",
            f"  com_B      [m]      {com[0]:12.6g} {com[1]:12.6g} {com[2]:12.6g}",
            f"  Jxx Jyy Jzz [kg m2] {j6[0]:12.6g} {j6[1]:12.6g} {j6[2]:12.6g}",
            f"  Jxy Jxz Jyz [kg m2] {j6[3]:12.6g} {j6[4]:12.6g} {j6[5]:12.6g}   (about B, body axes)",
            f"  physically consistent: {'yes' if final.physically_consistent else 'NO'} "
            f"(lambda_min of the pseudo-inertia {final.lambda_min_P:.4g})",
        ]
    if not detect_changes:
        lines.append("changes: none detected (change detection is off)")
    elif not run.changes:
        lines.append("changes: none detected")
    for c in run.changes:
        lines.append(
            f"change: detected at t = {c.t_detected:.6g} s (change near t = {c.t_change:.6g} s; "
            "the fit restarted)"
        )
    for t_resume, t_old in run.recalls:
        lines.append(
            f"  at t = {t_resume:.6g} s the data matched the fit from before t = {t_old:.6g} s: resumed"
        )
    for w in warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def run_cli(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if isinstance(args.smooth, int) and args.method == "fd":
        raise BadInput(
            f"--smooth {args.smooth}: --method fd uses the logged twists, not the poses; smoothing applies "
            "to dqvi4 / dqvi"
        )
    log = _read_log(args)
    if isinstance(args.smooth, int) and args.smooth > log.n_samples:
        raise BadInput(
            f"--smooth {args.smooth}: the window is longer than the log ({log.n_samples} pose samples); "
            "expected an odd N of at most the number of samples"
        )
    if args.method == "fd" and log.twists is None:
        raise BadInput(
            f"{args.log}: --method fd needs the twist columns wx,wy,wz,vx,vy,vz, which the log does not have"
        )
    try:
        run = estimate_from_log(
            log,
            args.method,
            consistency=args.consistency,
            forgetting=args.forgetting,
            smooth=args.smooth,
            detect_changes=args.detect_changes,
            instruments=args.instruments,
        )
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    run, unexcited = _unexcited_run(run, log)
    if args.trace:
        try:
            _write_trace(args.trace, run)
        except OSError as exc:
            raise BadInput(f"--trace {args.trace}: cannot write ({exc.strerror or exc})") from None
    for path in args.export:
        try:
            export_estimate(
                path, run.final, log_name=os.path.basename(os.path.normpath(args.log)), method=run.method
            )
        except ValueError as exc:
            raise BadInput(str(exc)) from None
        except OSError as exc:
            raise BadInput(f"--export {path}: cannot write ({exc.strerror or exc})") from None
    warnings = _log_warnings(log, run) + _run_warnings(run) + unexcited
    if not unexcited:
        warnings += _final_warnings(run)
    if args.json:
        out = _with_outliers(_result_json(run, log, warnings), run)
        _check_finite_json(out)
        print(json.dumps(out, allow_nan=False))
    else:
        print(
            _table(run, args.log, log.n_samples, args.smooth, args.consistency, args.detect_changes, warnings)
        )
    return 0


def _run_warnings(run: EstimationRun) -> list[str]:
    """The estimator's summary lines; "the last good estimate was kept" only when there was one."""
    if _usable(run.final.pi):
        return list(run.warnings)
    kept = "the last good estimate was kept"
    return [w.replace(kept, "there was no earlier good estimate") for w in run.warnings]


def _read_log(args: argparse.Namespace) -> RobotLog:
    """The log of ``args.log`` (CSV or bag) with the bag options applied; BadInput on any error."""
    bag = os.path.exists(args.log) and is_bag(args.log)
    if bag and os.path.isdir(args.log) and not os.path.exists(os.path.join(args.log, "metadata.yaml")):
        raise BadInput(f"{args.log}: is a directory, expected a CSV file or a ROS 2 bag (with metadata.yaml)")
    if not bag:
        for flag, value in (
            ("--pose-topic", args.pose_topic),
            ("--wrench-topic", args.wrench_topic),
            ("--inertia-topic", args.inertia_topic),
        ):
            if value is not None:
                raise BadInput(f"{flag}: only for ROS bags; {args.log} is read as a CSV log")
        if args.time != "header":
            raise BadInput(f"--time {args.time}: only for ROS bags; a CSV log has one time column")
        if args.torque_about == "configured-com":
            raise BadInput(
                "--torque-about configured-com: only for ROS bags (the CoM comes from the inertia topic); "
                "for a CSV log give the point x,y,z"
            )
    try:
        if bag:
            return read_bag(
                args.log,
                pose_topic=args.pose_topic,
                wrench_topic=args.wrench_topic,
                inertia_topic=args.inertia_topic,
                torque_about=args.torque_about,
                time=args.time,
            )
        log = read_log_csv(args.log)
    except FileNotFoundError:
        raise BadInput(f"{args.log}: no such file") from None
    except IsADirectoryError:
        raise BadInput(f"{args.log}: is a directory, expected a CSV file or a ROS bag") from None
    except PermissionError:
        raise BadInput(f"{args.log}: permission denied") from None
    except UnicodeDecodeError as exc:
        raise BadInput(f"{args.log}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    except OSError as exc:
        raise BadInput(f"{args.log}: cannot read ({exc.strerror or exc})") from None
    if isinstance(args.torque_about, tuple):
        c0 = np.asarray(args.torque_about)
        log = replace(
            log,
            wrenches=torque_about_B(log.wrenches, c0),
            command_wrenches=None
            if log.command_wrenches is None
            else torque_about_B(log.command_wrenches, c0),
        )
    return log


def _check_finite_json(obj: Any) -> None:
    """Guard the promise of no silent NaN in the output."""
    if isinstance(obj, float) and not math.isfinite(obj):
        raise RuntimeError("internal error: non-finite number in the JSON output")
    if isinstance(obj, dict):
        for v in obj.values():
            _check_finite_json(v)
    elif isinstance(obj, (list, tuple, np.ndarray)):
        for v in obj:
            _check_finite_json(v)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``freeflyer-estimate`` and ``python -m adaptive``; returns the exit status."""
    try:
        return run_cli(argv)
    except BadInput as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
