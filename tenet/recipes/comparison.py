"""The six-benchmark comparison (the paper's main figure): TeNet, TeNet-MSE and TeNet-Contrast,
with and without the quantities channel, mean +- std over training seeds, from `tenet-eval --json`
results.

    python -m tenet.recipes.comparison RESULTS.json ... --figure comparison.png --table comparison.md

The inputs of the published figure and table live in docs/results/evals/, one file per evaluated run
(those from before 22 Dec 2026 are transcribed from the docs' tables; their JSONs were not kept):

    python -m tenet.recipes.comparison docs/results/evals/*.json --figure docs/results/comparison.png --table comparison.md

Each results file is one evaluated checkpoint; files that share (suite, grounding, quantities)
are the seeds of one cell (their checkpoints must differ, so a result given twice is refused rather
than counted as another seed). The table lists every cell with its per-seed values and the
evaluation commands, so a reader can re-run any of them; benchmarks with no result are drawn as
"not run", never left out.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from tenet.cli import run_main
from tenet.errors import TenetError
from tenet.recipes.plot import _pyplot, check_plot_path, save_figure
from tenet.recipes.report import report_main

PROG = "python -m tenet.recipes.comparison"
BENCHMARKS = ("cheetah-vel", "cheetah-dir", "ant-dir", "ml1-pick-place", "mt10", "mt50")
VARIANTS = {"none": "TeNet", "mse": "TeNet-MSE", "contrastive": "TeNet-Contrast"}
METRIC_LABEL = {"success": "success rate (L0)", "return": "return"}
PANEL_METRIC = {"cheetah-vel": ("velocity_abs_error", "|achieved - instructed| (m/s), lower is better")}
"""benchmarks whose panel shows an error instead of the return (Cheetah-Vel's return is that error)"""


@dataclass
class Cell:
    """One (benchmark, grounding, quantities) cell: a value per training seed."""

    suite: str
    grounding: str
    quantities: bool
    metric: str
    values: dict[str, float] = field(default_factory=dict)  # run (checkpoint sha256) -> held-out L0 metric
    extra: dict[str, dict[str, float]] = field(default_factory=dict)  # e.g. L1, L2, velocity error
    seeds: dict[str, object] = field(default_factory=dict)  # run -> training seed (None: not recorded)
    commands: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return VARIANTS[self.grounding] + (" + quantities" if self.quantities else "")

    def mean_std(self, values: dict[str, float] | None = None) -> tuple[float, float]:
        v = list((self.values if values is None else values).values())
        return statistics.fmean(v), (statistics.pstdev(v) if len(v) > 1 else 0.0)


def _read(path: Path) -> dict:
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
        settings = results["settings"]
        _ = settings["suite"], settings["grounding"], settings["quantities"], settings["checkpoint_sha256"]
        _ = results["levels"]["L0"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise TenetError(f"{path} is not a tenet-eval --json results file ({type(exc).__name__})") from None
    return results


def cells_from_results(paths: list[Path]) -> list[Cell]:
    """Group evaluation results into cells, in benchmark order, then TeNet / MSE / Contrast."""
    cells: dict[tuple[str, str, bool], Cell] = {}
    for path in paths:
        results = _read(path)
        settings = results["settings"]
        grounding = str(settings["grounding"]).split(" ", 1)[0]
        if grounding not in VARIANTS:
            raise TenetError(f"{path}: unknown grounding {settings['grounding']!r}")
        run = str(settings["checkpoint_sha256"])
        key = (settings["suite"], grounding, settings["quantities"] != "off")
        metric = "return" if results.get("metric") == "return" else "success"
        cell = cells.setdefault(key, Cell(*key, metric=metric))
        if run in cell.values:
            raise TenetError(f"{path}: a second result for the same checkpoint ({cell.label} on {key[0]})")
        if metric != cell.metric:
            raise TenetError(f"{path}: {metric} results mixed with {cell.metric} results for {key[0]}")
        levels = results["levels"]
        cell.values[run] = float(levels["L0"][f"mean_{metric}"])
        cell.seeds[run] = settings.get("train_seed")
        for level in ("L1", "L2"):
            if level in levels:
                cell.extra.setdefault(level, {})[run] = float(levels[level][f"mean_{metric}"])
        for name in ("velocity_abs_error", "heading_abs_error"):
            if f"mean_{name}" in levels["L0"]:
                cell.extra.setdefault(name, {})[run] = float(levels["L0"][f"mean_{name}"])
        cell.commands.append(settings.get("command", ""))
    order = {name: i for i, name in enumerate(BENCHMARKS)}
    variants = list(VARIANTS)
    return sorted(cells.values(), key=lambda c: (order.get(c.suite, len(order)), c.suite, c.quantities,
                                                 variants.index(c.grounding)))


def table(cells: list[Cell]) -> str:
    """Markdown: a row per cell, mean +- std over seeds, the per-seed values, L1/L2 and errors."""
    lines = ["| benchmark | variant | seeds | L0 mean ± std | per seed | L1 | L2 | error |",
             "|---|---|---|---|---|---|---|---|"]
    for c in cells:
        mean, std = c.mean_std()
        digits = 1 if c.metric == "return" else 3
        runs = sorted(c.values, key=lambda r: (c.seeds[r] is None, str(c.seeds[r]), r))
        per_seed = " / ".join(f"{c.values[r]:.{digits}f}" for r in runs)
        levels = [f"{c.mean_std(c.extra[lv])[0]:.{digits}f}" if lv in c.extra else "–" for lv in ("L1", "L2")]
        errors = [f"{c.mean_std(v)[0]:.3f} m/s" if k == "velocity_abs_error" else f"{c.mean_std(v)[0]:.1f}°"
                  for k, v in c.extra.items() if k.endswith("_abs_error")]
        lines.append(f"| {c.suite} | {c.label} | {len(c.values)} | {mean:.{digits}f} ± {std:.{digits}f} | "
                     f"{per_seed} | {levels[0]} | {levels[1]} | {', '.join(errors) or '–'} |")
    return "\n".join(lines) + "\n"


def figure(cells: list[Cell], path: str) -> Path:
    """A panel per benchmark, a bar per variant (mean +- std over seeds, seed count above);
    benchmarks without results say "not run"."""
    p = check_plot_path(path)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.2), dpi=150)
    colours = {"none": "#4c72b0", "mse": "#dd8452", "contrastive": "#55a868"}
    for ax, suite in zip(axes.flat, BENCHMARKS):
        mine = [c for c in cells if c.suite == suite]
        ax.set_title(suite, fontsize=10)
        if not mine:
            ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, color="0.5")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        name, ylabel = PANEL_METRIC.get(suite, ("", METRIC_LABEL[mine[0].metric]))
        for i, c in enumerate(mine):
            mean, std = c.mean_std(c.extra[name] if name in c.extra else None)
            ax.bar(i, mean, yerr=std, capsize=3, color=colours[c.grounding], hatch="//" if c.quantities else None,
                   edgecolor="white" if not c.quantities else "0.2")
            ax.annotate(f"n={len(c.values)}", (i, mean + std), ha="center", va="bottom", fontsize=7,
                        xytext=(0, 2), textcoords="offset points")
        ax.set_xticks(range(len(mine)))
        crowded = len(mine) > 4  # six bars: break the variant's name too, so the labels do not overlap
        ax.set_xticklabels([(c.label.replace("TeNet-", "TeNet-\n") if crowded else c.label)
                            .replace(" + quantities", "\n+ q") for c in mine], fontsize=7)
        ax.set_ylabel(ylabel, fontsize=8)
        if mine[0].metric == "success":
            ax.set_ylim(0, 1.08)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Held-out tasks, L0 sentences: mean ± std over training seeds (n); hatched: quantities on",
                 fontsize=10)
    fig.tight_layout()
    return save_figure(plt, fig, p)


def _main(argv: list[str] | None) -> int:
    return report_main(argv, PROG, __doc__.splitlines()[0], "tenet-eval --json files, one per evaluated checkpoint",
                       cells_from_results, table, figure)


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
