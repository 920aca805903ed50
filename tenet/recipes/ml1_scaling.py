"""The ML1 task-scaling study (the paper's figure): held-out success against the number of tasks.

    python -m tenet.recipes.ml1_scaling RESULTS.json ... --figure ml1-scaling.png --table ml1-scaling.md

Each input is the `tenet-eval --json` result of one checkpoint trained on `ml1-pick-place:N` (N = 50
is the plain `ml1-pick-place`), evaluated on its held-out tenth. The study's commands (the shards
of every sampled N are shared, so collecting the largest N once serves all of them):

    tenet-collect --suite ml1-pick-place:1600 --episodes 20 --workers 2
    tenet-train --suite ml1-pick-place:N --episodes 20 --steps 6000 --eval-every 0 --grounding contrastive \\
        --quantities on --out ml1-nN.safetensors
    tenet-eval --checkpoint ml1-nN.safetensors --episodes 50 --json ml1-nN.json

Rows with the same N and training setup are seeds of one point (mean and spread). A record marked
"transcribed" (numbers copied from the docs, its JSON not kept) gives its mean alone; its held-out count
is the suite's tenth and its rollouts those of the command it quotes. Where a result's
checkpoint is still at the path it names and has the hash it names, the table also gives the fit's
wall time from the checkpoint, so each point's CPU cost stands beside its score.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from tenet.checkpoint import load_checkpoint
from tenet.cli import run_main
from tenet.errors import TenetError
from tenet.recipes.plot import _pyplot, check_plot_path, save_figure
from tenet.recipes.report import report_main
from tenet.suites.registry import parse_suite_name

PROG = "python -m tenet.recipes.ml1_scaling"
PLAIN = "ml1-pick-place"
PLAIN_TASKS = 50
PAPER = {50: 0.80, 1600: 0.99}
"""TeNet-Contrast in the paper's text (section "Does scaling the number of training tasks improve TeNet's
generalization?"); its figure's other points are not given as numbers."""


@dataclass
class Point:
    """One N and training setup: a held-out success per evaluated checkpoint (its seeds)."""

    n_tasks: int
    setup: str  # grounding and quantities, e.g. "contrastive, quantities x,y,z"
    success: dict[str, float] = field(default_factory=dict)  # checkpoint sha256 -> held-out L0 success
    held_out: int = 0
    episodes: int = 0  # rollouts per held-out task
    eval_seconds: list[float] = field(default_factory=list)
    fit_seconds: list[float] = field(default_factory=list)
    transcribed: int = 0  # results copied from the docs' tables, their JSON not kept

    def mean_std(self) -> tuple[float, float]:
        values = list(self.success.values())
        return statistics.fmean(values), (statistics.pstdev(values) if len(values) > 1 else 0.0)


def task_count(suite: object) -> int:
    """ml1-pick-place -> 50, ml1-pick-place:N -> N; any other suite is refused."""
    name = str(suite)
    try:
        base, count = parse_suite_name(name)
    except TenetError:  # "ml1-pick-place:x": said below, as for any other suite
        base, count = "", None
    if base != PLAIN or (count is not None and count < 1):
        raise TenetError(f"suite {name!r} is not ml1-pick-place or ml1-pick-place:N")
    return PLAIN_TASKS if count is None else count


def _read(path: Path) -> dict:
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
        settings = results["settings"]
        _ = settings["suite"], settings["checkpoint_sha256"], float(results["levels"]["L0"]["mean_success"])
        if not results.get("transcribed"):  # a transcribed record keeps only the docs' mean
            _ = results["levels"]["L0"]["per_task"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise TenetError(f"{path} is not a tenet-eval --json success result ({type(exc).__name__})") from None
    return results


def _episodes_in(command: str) -> int:
    """Rollouts per task from a tenet-eval command line (a transcribed record keeps only the command)."""
    words = command.split()
    for flag, value in zip(words, words[1:]):
        if flag == "--episodes" and value.isdigit():
            return int(value)
    return 0


def fit_seconds(settings: dict) -> float | None:
    """The fit's wall time from the checkpoint the result names, if it is still there and unchanged."""
    path = Path(str(settings.get("checkpoint", "")))
    if not settings.get("checkpoint") or not path.is_file():
        return None
    ckpt = load_checkpoint(path)
    if ckpt.sha256 != settings["checkpoint_sha256"]:
        return None
    seconds = ckpt.metrics.get("train_seconds")
    return float(seconds) if isinstance(seconds, (int, float)) and not isinstance(seconds, bool) else None


def points_from_results(paths: list[Path]) -> list[Point]:
    points: dict[tuple[int, str], Point] = {}
    for path in paths:
        results = _read(path)
        settings = results["settings"]
        n = task_count(settings["suite"])
        quantities = settings.get("quantities", "off")
        setup = f"{str(settings.get('grounding', 'none')).split(' ', 1)[0]}, quantities " + (
            ",".join(quantities) if isinstance(quantities, list) and quantities else "off")
        point = points.setdefault((n, setup), Point(n, setup))
        run = str(settings["checkpoint_sha256"])
        if run in point.success:
            raise TenetError(f"{path}: a second result for the same checkpoint (N = {n})")
        level = results["levels"]["L0"]
        held_out = len(level["per_task"]) if "per_task" in level else n // 10  # the suite's held-out tenth
        if point.held_out and held_out != point.held_out:
            raise TenetError(f"{path}: {held_out} held-out tasks where another N = {n} result has {point.held_out}")
        point.held_out = held_out
        point.episodes = int(settings.get("episodes") or _episodes_in(str(settings.get("command", ""))))
        point.transcribed += bool(results.get("transcribed"))
        point.success[run] = float(level["mean_success"])
        if isinstance(results.get("eval_seconds"), (int, float)):
            point.eval_seconds.append(float(results["eval_seconds"]))
        seconds = fit_seconds(settings)
        if seconds is not None:
            point.fit_seconds.append(seconds)
    return sorted(points.values(), key=lambda p: (p.setup, p.n_tasks))


def _seconds(values: list[float]) -> str:
    return " / ".join(f"{v:.0f}" for v in values) if values else "–"


def table(points: list[Point]) -> str:
    lines = ["| N | setup | held-out tasks × rollouts | seeds | success mean ± std | fit s | eval s | paper |",
             "|---|---|---|---|---|---|---|---|"]
    for p in points:
        mean, std = p.mean_std()
        paper = f"{PAPER[p.n_tasks]:.2f}" if p.n_tasks in PAPER else "–"
        seeds = f"{len(p.success)}" + (f" ({p.transcribed} transcribed)" if p.transcribed else "")
        lines.append(f"| {p.n_tasks} | {p.setup} | {p.held_out} × {p.episodes} | {seeds} | "
                     f"{mean:.3f} ± {std:.3f} | {_seconds(p.fit_seconds)} | {_seconds(p.eval_seconds)} | {paper} |")
    return "\n".join(lines) + "\n"


def figure(points: list[Point], path: str) -> Path:
    """Success against N on a log axis, a line per setup (mean ± std over seeds), the paper's two
    stated points beside them."""
    p = check_plot_path(path)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.6, 3.4), dpi=150)
    for setup in dict.fromkeys(pt.setup for pt in points):
        mine = [pt for pt in points if pt.setup == setup]
        stats = [pt.mean_std() for pt in mine]
        ax.errorbar([pt.n_tasks for pt in mine], [m for m, _ in stats], yerr=[s for _, s in stats], marker="o",
                    capsize=3, label=f"ours: {setup}")
    ax.plot(list(PAPER), list(PAPER.values()), "k^", linestyle="none", label="paper: TeNet-Contrast")
    ax.set_xscale("log", base=2)
    ticks = sorted({pt.n_tasks for pt in points} | set(PAPER))
    ax.set_xticks(ticks)
    ax.set_xticklabels([str(t) for t in ticks], fontsize=8)
    ax.set_xlabel("training + held-out tasks N (10 % held out)", fontsize=8)
    ax.set_ylabel("held-out success (L0)", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    return save_figure(plt, fig, p)


def _main(argv: list[str] | None) -> int:
    return report_main(argv, PROG, __doc__.splitlines()[0],
                       "tenet-eval --json files of ml1-pick-place[:N] checkpoints", points_from_results, table, figure)


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
