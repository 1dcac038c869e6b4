"""The figures: per-parameter error over time (Fig. 4 / Fig. 5 style) and the Table I bars.

matplotlib is imported inside the functions: the rest of the package does not need it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adaptive.inertia import InertialParameters
from adaptive.robots import PAPER_MAIN

from .estimators import OnlineTrace, parameter_errors
from .experiment import GROUPS, METHODS, PARAMETER_NAMES, Config
from .numbers import median_iqr
from .reference import DESIGN_RATIOS, PAPER_RATIOS
from .runs import SetResult

__all__ = ["METHOD_COLORS", "plot_parameter_errors", "plot_table", "write_figures", "write_small_png"]

METHOD_COLORS = {
    "dqvi": "tab:blue",
    "dqvi4": "tab:green",
    "fd_forward": "tab:red",
    "fd_central": "tab:orange",
}


def plot_parameter_errors(
    traces: dict[str, OnlineTrace], truth: InertialParameters, title: str, path: Path
) -> None:
    """Relative error of each of the ten parameters over time, one line per method."""
    import matplotlib.pyplot as plt

    styles = {m: (METHOD_COLORS[m], "-" if m in ("dqvi", "fd_forward") else "--") for m in METHODS}
    fig, axes = plt.subplots(2, 5, figsize=(13, 5.2), sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.1, top=0.88, wspace=0.28, hspace=0.25)
    for method, trace in traces.items():
        err = parameter_errors(trace.pi[trace.has_estimate], truth)
        t = trace.t[trace.has_estimate]
        color, ls = styles[method]
        for j, ax in enumerate(axes.flat):
            ax.semilogy(t, np.maximum(err[:, j], 1e-9), ls, color=color, lw=1.0, label=METHODS[method])
    for j, ax in enumerate(axes.flat):
        ax.set_title(PARAMETER_NAMES[j], fontsize=10)
        ax.set_ylim(1e-7, 10.0)
        ax.grid(True, which="major", alpha=0.3)
        if j >= 5:
            ax.set_xlabel("t [s]")
        if j % 5 == 0:
            ax.set_ylabel("relative error")
    axes.flat[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_table(results: dict[str, SetResult], config: Config, path: Path) -> None:
    """Table I as bars: ratios beside the reference values, and the absolute errors."""
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(3.2 * len(names), 6.4))
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.05, top=0.95, wspace=0.3, hspace=0.25)
    x = np.arange(3)
    for c, name in enumerate(names):
        res = results[name]
        ax = axes[0, c]
        med, lo, hi = median_iqr(res.ratios())
        ax.bar(x, med, color="tab:gray", alpha=0.6, label=f"reproduced (median, IQR, {config.seeds} seeds)")
        ax.errorbar(x, med, yerr=[med - lo, hi - med], fmt="none", color="k", capsize=3)
        ax.plot(x, [s[0] for s in DESIGN_RATIOS[name]], "o", color="tab:green", label="design reference")
        if PAPER_RATIOS[name] is not None:
            ax.plot(x, PAPER_RATIOS[name], "x", color="tab:red", ms=9, mew=2, label="paper Table I")
        ax.axhline(10.0, color="gray", ls=":", lw=1)
        ax.axhline(1.0, color="gray", ls="-", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylim(0.3, 500)
        ax.set_xticks(x, GROUPS)
        ax.set_title(f"set {name}: FD forward / DQVI", fontsize=10)
        if c == 1:
            ax.legend(fontsize=7, loc="upper left")
        ax = axes[1, c]
        width = 0.2
        for k, (m, label) in enumerate(METHODS.items()):
            med, lo, hi = median_iqr(res.noisy[m])
            ax.bar(x + (k - 1.5) * width, med, width, label=label, color=METHOD_COLORS[m])
            ax.errorbar(x + (k - 1.5) * width, med, yerr=[med - lo, hi - med], fmt="none", color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(x, GROUPS)
        ax.set_title(f"set {name}: final error (noisy)", fontsize=10)
        if c == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_figures(results: dict[str, SetResult], config: Config, out_dir: Path) -> None:
    """``fig4_main_noise_free.png``, ``fig5_main_noisy.png`` and ``table1.png`` in ``out_dir``
    (the main set's traces must have been kept)."""
    plot_parameter_errors(
        results["main"].traces_noise_free,
        PAPER_MAIN,
        "Fig. 4 style — main set, noise-free: relative error of each parameter (online, recursive QR + SDP)",
        out_dir / "fig4_main_noise_free.png",
    )
    plot_parameter_errors(
        results["main"].traces_seed0,
        PAPER_MAIN,
        "Fig. 5 style — main set, the paper's noise (seed 0): relative error of each parameter "
        "(online, recursive QR + SDP)",
        out_dir / "fig5_main_noisy.png",
    )
    plot_table(results, config, out_dir / "table1.png")


def write_small_png(src: Path, dst: Path) -> None:
    """Copy a PNG, palette-quantised to 64 colours when Pillow is available (about 3× smaller)."""
    try:
        from PIL import Image
    except ImportError:
        dst.write_bytes(src.read_bytes())
        return
    with Image.open(src) as im:
        im.convert("RGB").quantize(colors=64).save(dst, optimize=True)
