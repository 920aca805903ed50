"""The encoder probe: ridge readout of a task's number from sentence embeddings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tenet.cli import text_probe as text_probe_cli
from tenet.recipes import text_probe


def test_heading_error_wraps_around_the_circle():
    predicted = np.array([[np.cos(np.deg2rad(359.0)), np.sin(np.deg2rad(359.0))], [0.0, -2.0]])
    np.testing.assert_allclose(text_probe.goal_error("ant-dir", predicted, np.array([1.0, 180.0])), [2.0, 90.0])


def test_ridge_recovers_a_linear_map_and_cv_prefers_little_shrinkage():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 5))
    goals = np.repeat(np.arange(20, dtype=float), 10)
    x[:, 0] = goals  # the goal is the first feature exactly
    w = text_probe.ridge_fit(x, text_probe.goal_targets("cheetah-vel", goals), 1e-4)
    np.testing.assert_allclose(text_probe.ridge_predict(w, x)[:, 0], goals, atol=1e-3)
    ridge, scores = text_probe.choose_ridge("cheetah-vel", x, goals)
    assert ridge == min(text_probe.RIDGES) and scores[ridge] < 0.01


def test_probe_on_minilm_reads_velocity_from_the_sentences(tmp_path, capsys):
    out = tmp_path / "probe.json"
    with pytest.raises(SystemExit) as exit_info:
        text_probe_cli.main(["--suite", "cheetah-vel", "--json", str(out)])
    assert exit_info.value.code == 0
    result = json.loads(out.read_text())
    block = result["levels"]["L0"]
    assert set(block["per_task"]) == {"vel-0.225", "vel-0.6", "vel-1.2", "vel-1.8", "vel-2.025"}
    # far better than guessing the training mean (~1.5 m/s), far from exact
    assert 0.01 < block["mean_error"] < 0.6
    cv = {float(k): v for k, v in result["cv_error"].items()}
    assert result["train_error"] < cv[result["ridge"]]  # unseen goals are harder than seen ones
    assert "mean error" in capsys.readouterr().out


@pytest.mark.parametrize("argv,message", [
    (["--suite", "cheetah-dir"], "continuous goal"),
    (["--suite", "nope"], "unknown suite"),
    (["--levels", "L9"], "unknown level"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        text_probe_cli.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
