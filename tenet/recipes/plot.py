"""Figures from evaluation results: Cheetah-Vel achieved vs instructed velocity (the paper's figure).

matplotlib is imported lazily (only `tenet-eval --plot` needs it) with the Agg backend, so no
display is required; the file is written to a temporary name and moved in place.
"""

from __future__ import annotations

from pathlib import Path

from tenet.errors import TenetError
from tenet.paths import atomic_output, check_output_path

FORMATS = ("png", "pdf", "svg")
_MARKERS = ("o", "s", "^", "D")


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise TenetError("--plot needs matplotlib, which is not installed (pip install matplotlib)") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def check_plot_path(path: str) -> Path:
    """Fail before a long evaluation: known format, existing directory, matplotlib importable."""
    p = Path(path).expanduser()
    if p.suffix.lower().lstrip(".") not in FORMATS:
        raise TenetError(f"plot file '{path}' must end in {', '.join('.' + f for f in FORMATS)}")
    check_output_path(p, "plot file")
    _pyplot()
    return p


def velocity_points(results: dict) -> dict[str, list[dict]]:
    """Per level: (instructed, achieved mean, achieved std, out-of-distribution?) per evaluated target."""
    series: dict[str, list[dict]] = {}
    for level, cell in results["levels"].items():
        cells = [(d, False) for d in cell["detail"].values()]
        cells += [(d, True) for d in cell.get("extrapolation", {}).values()]
        points = [{"instructed": d["instructed_velocity"], "mean": d["achieved_velocity_mean"],
                   "std": d["achieved_velocity_std"], "ood": ood}
                  for d, ood in cells if "instructed_velocity" in d]
        if points:
            series[level] = sorted(points, key=lambda q: q["instructed"])
    if not series:
        raise TenetError("no achieved-velocity results to plot (cheetah-vel evaluations only)")
    return series


def velocity_plot(results: dict, path: str) -> Path:
    """Achieved vs instructed velocity, mean +- std over rollouts, identity line; OOD points hollow."""
    p = check_plot_path(path)
    plt = _pyplot()
    series = velocity_points(results)
    fig, ax = plt.subplots(figsize=(4.8, 4.2), dpi=150)
    top = max(q["instructed"] for pts in series.values() for q in pts)
    top = max(top, max(q["mean"] + q["std"] for pts in series.values() for q in pts)) * 1.08
    ax.plot([0, top], [0, top], color="0.6", linestyle="--", linewidth=1, label="achieved = instructed")
    settings = results.get("settings", {})
    for i, (level, pts) in enumerate(series.items()):
        marker = _MARKERS[i % len(_MARKERS)]
        held = [q for q in pts if not q["ood"]]
        ood = [q for q in pts if q["ood"]]
        line = ax.errorbar([q["instructed"] for q in held], [q["mean"] for q in held],
                           yerr=[q["std"] for q in held], marker=marker, linestyle="-", capsize=3,
                           label=f"{level} held-out targets")
        if ood:
            ax.errorbar([q["instructed"] for q in ood], [q["mean"] for q in ood], yerr=[q["std"] for q in ood],
                        marker=marker, linestyle="none", capsize=3, color=line[0].get_color(),
                        markerfacecolor="white", label=f"{level} out of distribution")
    train_max = settings.get("train_max_velocity")
    if train_max:
        ax.axvline(train_max, color="0.8", linewidth=1, label="largest training target")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_aspect("equal")
    ax.set_xlabel("instructed velocity (m/s)")
    ax.set_ylabel(f"achieved velocity (m/s), last {settings.get('velocity_window', 20)} steps")
    n = settings.get("episodes")
    ax.set_title("HalfCheetah-Vel" + (f" ({n} rollouts per point)" if n else ""), fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return save_figure(plt, fig, p, "plot file")


def save_figure(plt, fig, path: Path, what: str = "figure") -> Path:
    """Write `fig` to `path` (its suffix names the format) through a temporary file; close it either way."""
    try:
        with atomic_output(path, what) as tmp:
            fig.savefig(tmp, format=path.suffix.lower().lstrip("."))
    finally:
        plt.close(fig)
    return path
