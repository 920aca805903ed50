"""The six-benchmark comparison recipe: cells grouped from tenet-eval results, mean +- std over
seeds, refusals of what is not a result or is given twice, and the figure and table it writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tenet.errors import TenetError
from tenet.recipes.comparison import cells_from_results, table
from _helpers import run_recipe

EVALS = Path(__file__).resolve().parents[1] / "docs" / "results" / "evals"


def result(path, suite="mt10", grounding="none", quantities="off", value=0.9, sha="a", l1=None, seed=0,
           metric="success", error=None):
    """A minimal tenet-eval --json file: the keys the recipe reads."""
    key = f"mean_{metric}"
    levels = {"L0": {key: value, **({"mean_velocity_abs_error": error} if error is not None else {})}}
    if l1 is not None:
        levels["L1"] = {key: l1}
    body = {"levels": levels, "settings": {"suite": suite, "grounding": grounding, "quantities": quantities,
                                           "checkpoint_sha256": sha, "train_seed": seed, "command": f"tenet-eval {sha}"}}
    if metric == "return":
        body["metric"] = "return"
    path.write_text(json.dumps(body))
    return path


def test_seeds_of_a_variant_form_one_cell_with_mean_and_std(tmp_path):
    files = [result(tmp_path / "a.json", value=1.0, sha="a", l1=0.9, seed=0),
             result(tmp_path / "b.json", value=0.8, sha="b", l1=0.7, seed=1),
             result(tmp_path / "c.json", grounding="contrastive (weight 0.1, temperature 0.1)", value=0.5, sha="c"),
             result(tmp_path / "d.json", suite="cheetah-vel", quantities=["velocity"], value=-20.0, sha="d",
                    metric="return", error=0.08)]
    cells = cells_from_results(files)
    assert [(c.suite, c.label) for c in cells] == [("cheetah-vel", "TeNet + quantities"), ("mt10", "TeNet"),
                                                   ("mt10", "TeNet-Contrast")]
    tenet = cells[1]
    assert tenet.mean_std() == pytest.approx((0.9, 0.1))
    assert tenet.mean_std(tenet.extra["L1"]) == pytest.approx((0.8, 0.1))
    text = table(cells)
    assert "| mt10 | TeNet | 2 | 0.900 ± 0.100 | 1.000 / 0.800 | 0.800 | – |" in text
    assert "0.080 m/s" in text and "| cheetah-vel | TeNet + quantities | 1 | -20.0 ± 0.0 |" in text


def test_a_result_given_twice_or_not_a_result_is_refused(tmp_path):
    first = result(tmp_path / "a.json", sha="same")
    again = result(tmp_path / "b.json", sha="same")
    with pytest.raises(TenetError, match="second result for the same checkpoint"):
        cells_from_results([first, again])
    junk = tmp_path / "junk.json"
    junk.write_text('{"levels": {}}')
    with pytest.raises(TenetError, match="not a tenet-eval --json results file"):
        cells_from_results([junk])
    unknown = result(tmp_path / "u.json", grounding="telepathy")
    with pytest.raises(TenetError, match="unknown grounding"):
        cells_from_results([unknown])


def test_command_writes_figure_and_table_and_refuses_bad_input(tmp_path):
    files = [str(result(tmp_path / f"{i}.json", value=0.9 + 0.05 * i, sha=str(i), seed=i)) for i in range(2)]
    fig, md = tmp_path / "cmp.png", tmp_path / "cmp.md"
    done = run_recipe("comparison", *files, "--figure", str(fig), "--table", str(md))
    assert done.returncode == 0, done.stderr[-2000:]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "| mt10 | TeNet | 2 |" in md.read_text()
    for argv, message in (([str(tmp_path / "missing.json")], "not a tenet-eval --json results file"),
                          ([*files, "--figure", str(tmp_path / "x.gif")], "must end in"),
                          ([*files, "--table", str(tmp_path / "no" / "t.md")], "does not exist")):
        bad = run_recipe("comparison", *argv)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.gif").exists()


def test_committed_records_are_results_of_distinct_runs():
    """docs/results/evals/ (the published comparison's inputs): every record reads as a result, and no
    run is there twice, in one cell or across cells."""
    files = sorted(EVALS.glob("*.json"))
    assert files, f"no records in {EVALS}"
    cells = cells_from_results(files)
    table(cells)
    runs = [json.loads(f.read_text(encoding="utf-8"))["settings"]["checkpoint_sha256"] for f in files]
    assert len(set(runs)) == len(runs) == sum(len(c.values) for c in cells)
