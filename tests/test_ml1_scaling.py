"""The ML1 scaling recipe: points by N and setup from tenet-eval results, the fit's cost from the
checkpoint when it is the one evaluated, refusals, and the figure and table it writes."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from tenet.errors import TenetError
from tenet.recipes import ml1_scaling
from tenet.recipes.ml1_scaling import points_from_results, table, task_count
from _helpers import run_recipe

STUDY = Path(__file__).resolve().parents[1] / "docs" / "results" / "evals" / "ml1-scaling"


def result(path, suite="ml1-pick-place:100", value=0.9, sha="a", held_out=10, episodes=50,
           grounding="contrastive (weight 0.1, temperature 0.1)", quantities=("x", "y", "z"), checkpoint=""):
    """A minimal tenet-eval --json success result: the keys the recipe reads."""
    per_task = {f"pick-place-goal-{9 + 10 * k:04d}": value for k in range(held_out)}
    body = {"levels": {"L0": {"mean_success": value, "per_task": per_task}}, "eval_seconds": 120.0,
            "settings": {"suite": suite, "grounding": grounding, "quantities": list(quantities),
                         "checkpoint": checkpoint, "checkpoint_sha256": sha, "episodes": episodes,
                         "command": f"tenet-eval {sha}"}}
    path.write_text(json.dumps(body))
    return path


def test_points_group_seeds_by_n_and_setup(tmp_path):
    files = [result(tmp_path / "a.json", suite="ml1-pick-place", value=1.0, sha="a", held_out=5),
             result(tmp_path / "b.json", value=0.9, sha="b"),
             result(tmp_path / "c.json", value=0.7, sha="c"),
             result(tmp_path / "d.json", suite="ml1-pick-place:1600", value=0.95, sha="d", held_out=160, episodes=5),
             result(tmp_path / "e.json", value=0.5, sha="e", grounding="none", quantities=())]
    points = points_from_results(files)
    assert [(p.n_tasks, p.setup) for p in points] == [
        (50, "contrastive, quantities x,y,z"), (100, "contrastive, quantities x,y,z"),
        (1600, "contrastive, quantities x,y,z"), (100, "none, quantities off")]
    assert points[1].mean_std() == pytest.approx((0.8, 0.1))
    text = table(points)
    assert "| 100 | contrastive, quantities x,y,z | 10 × 50 | 2 | 0.800 ± 0.100 | – | 120 / 120 | – |" in text
    assert "| 1600 | contrastive, quantities x,y,z | 160 × 5 | 1 | 0.950 ± 0.000 | – | 120 | 0.99 |" in text
    assert "| 50 |" in text and "| 0.80 |" in text  # the paper's stated point beside ours


def test_the_fit_cost_comes_only_from_the_checkpoint_evaluated(tmp_path, monkeypatch):
    ckpt = tmp_path / "ml1-n100.safetensors"
    ckpt.write_bytes(b"stand-in")  # load_checkpoint is replaced below: only the file's presence matters
    monkeypatch.setattr(ml1_scaling, "load_checkpoint",
                        lambda path: SimpleNamespace(sha256="good", metrics={"train_seconds": 1234.5}))
    same = result(tmp_path / "a.json", sha="good", checkpoint=str(ckpt))
    changed = result(tmp_path / "b.json", sha="other", checkpoint=str(ckpt))  # retrained since: not its cost
    gone = result(tmp_path / "c.json", sha="gone", checkpoint=str(tmp_path / "deleted.safetensors"))
    (point,) = points_from_results([same, changed, gone])
    assert point.fit_seconds == [1234.5] and len(point.success) == 3


def test_what_is_not_an_ml1_result_is_refused(tmp_path):
    assert task_count("ml1-pick-place") == 50 and task_count("ml1-pick-place:400") == 400
    for suite in ("mt10", "ml1-pick-place:x", "ml1-pick-place:"):
        with pytest.raises(TenetError, match="is not ml1-pick-place"):
            task_count(suite)
    with pytest.raises(TenetError, match="second result for the same checkpoint"):
        points_from_results([result(tmp_path / "a.json", sha="s"), result(tmp_path / "b.json", sha="s")])
    with pytest.raises(TenetError, match="held-out tasks where another"):
        points_from_results([result(tmp_path / "c.json", sha="1"), result(tmp_path / "d.json", sha="2", held_out=3)])
    junk = tmp_path / "junk.json"
    junk.write_text('{"levels": {"L0": {"mean_return": 3.0}}, "settings": {}}')
    with pytest.raises(TenetError, match="not a tenet-eval --json success result"):
        points_from_results([junk])


def test_command_writes_figure_and_table_and_refuses_bad_input(tmp_path):
    files = [str(result(tmp_path / f"{n}.json", suite=f"ml1-pick-place:{n}", value=0.8 + n / 10000, sha=str(n),
                        held_out=n // 10)) for n in (100, 200, 400)]
    fig, md = tmp_path / "scaling.png", tmp_path / "scaling.md"
    done = run_recipe("ml1_scaling", *files, "--figure", str(fig), "--table", str(md))
    assert done.returncode == 0, done.stderr[-2000:]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "| 400 | contrastive" in md.read_text()
    for argv, message in (([str(tmp_path / "missing.json")], "not a tenet-eval --json success result"),
                          ([*files, "--figure", str(tmp_path / "x.gif")], "must end in")):
        bad = run_recipe("ml1_scaling", *argv)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1


def test_the_committed_study_reads_as_distinct_runs_on_their_held_out_tenth():
    """docs/results/evals/ml1-scaling/ (the published figure's inputs): each record is a result of its own
    checkpoint, and every point was evaluated on the held-out tenth of its N."""
    files = sorted(STUDY.glob("*.json"))
    assert files, "no records of the scaling study"
    points = points_from_results(files)
    shas = [json.loads(f.read_text(encoding="utf-8"))["settings"]["checkpoint_sha256"] for f in files]
    assert len(set(shas)) == len(shas) == sum(len(p.success) for p in points)
    for p in points:
        assert p.held_out == p.n_tasks // 10, (p.n_tasks, p.held_out)
    table(points)


def test_a_transcribed_record_counts_as_a_seed_with_the_suites_held_out_tenth(tmp_path):
    record = {"transcribed": "copied from the docs", "levels": {"L0": {"mean_success": 0.8}},
              "settings": {"suite": "ml1-pick-place", "grounding": "contrastive", "quantities": ["x", "y", "z"],
                           "checkpoint_sha256": "transcribed:x", "command": "tenet-eval --checkpoint c --episodes 50"}}
    (tmp_path / "t.json").write_text(json.dumps(record))
    points = points_from_results([tmp_path / "t.json", result(tmp_path / "r.json", suite="ml1-pick-place",
                                                              value=1.0, sha="r", held_out=5)])
    assert len(points) == 1 and (points[0].held_out, points[0].episodes, points[0].transcribed) == (5, 50, 1)
    assert points[0].mean_std() == pytest.approx((0.9, 0.1))
    assert "| 2 (1 transcribed) |" in table(points)
    untranscribed = dict(record, transcribed="")
    (tmp_path / "u.json").write_text(json.dumps(untranscribed))
    with pytest.raises(TenetError, match="not a tenet-eval --json success result"):
        points_from_results([tmp_path / "u.json"])
