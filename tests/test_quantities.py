"""The quantity channel: numbers with units read from a sentence, their features, and a checkpoint
that reads them (tenet/quantities.py, `tenet-train --quantities on`)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from tenet.checkpoint import load_checkpoint
from tenet.errors import TenetError
from tenet.hypernet import HyperConfig, TeNet
from tenet import quantities
from tenet.quantities import (QuantityError, QuantitySlot, describe, feature_dim, features, fitted_slots,
                              outside_range, parse_quantities, read_slots, sentence_features, spec_from_dict,
                              spec_to_dict)
from tenet.suites import get_suite

SPEED = (QuantitySlot("velocity", "speed", "m/s"),)
HEADING = (QuantitySlot("heading", "angle", "deg"),)
GOAL = (QuantitySlot("x", "length", "cm", "x"), QuantitySlot("y", "length", "cm", "y"),
        QuantitySlot("z", "length", "cm", "z"))
DIRECTION = (QuantitySlot("direction", "direction", "sign"),)

CASES = [  # sentence, slots, expected values (NaN: not given)
    ("Run forward at 1.5 m/s.", SPEED, [1.5]),
    ("Run forward at 1.5m/s.", SPEED, [1.5]),
    ("Move forward with target velocity 0.075 m/s.", SPEED, [0.075]),
    ("Go forward at 2 metres per second.", SPEED, [2.0]),
    ("Run with a velocity of 3.0 meters per second", SPEED, [3.0]),
    ("Cover ground forwards at 0.6 metres each second.", SPEED, [0.6]),
    ("Run at 5.4 km/h.", SPEED, [1.5]),
    ("Run at 150 cm/s", SPEED, [1.5]),
    ("Run forward at one point five metres per second.", SPEED, [1.5]),
    ("Sprint at two m/s", SPEED, [2.0]),
    ("Run at .5 m/s", SPEED, [0.5]),
    ("Move backward at -1.2 m/s", SPEED, [-1.2]),
    ("Run as fast as you can.", SPEED, [math.nan]),
    ("Run at 1.5 m/s and keep 1.5 m/s", SPEED, [1.5]),
    ("Run at 1.5", SPEED, [1.5]),  # a bare number: the suite's one slot, in its unit
    ("Walk in the direction of 43.2 degrees.", HEADING, [43.2]),
    ("Walk toward 90° (north).", HEADING, [90.0]),
    ("Proceed along the 216-degree direction.", HEADING, [216.0]),
    ("Head north-east at 45 deg", HEADING, [45.0]),
    ("Walk at ninety degrees", HEADING, [90.0]),
    ("Walk at one hundred and eighty degrees", HEADING, [180.0]),
    ("Walk at two hundred seventy degrees", HEADING, [270.0]),
    ("Turn to minus forty-five degrees", HEADING, [-45.0]),
    ("Walk at -30 degrees", HEADING, [-30.0]),
    ("Walk at 1.5708 radians", HEADING, [90.0]),
    ("Walk at 3.14159265 rad", HEADING, [180.0]),
    ("Using all four legs, scurry at 122.4 degrees", HEADING, [122.4]),
    ("Walk east.", HEADING, [math.nan]),
    ("Place the puck at x = 10.5 cm, y = 85.0 cm, z = 20.3 cm.", GOAL, [10.5, 85.0, 20.3]),
    ("Place the puck at x=-3.1 cm, y=81.2 cm, z=5.0 cm.", GOAL, [-3.1, 81.2, 5.0]),
    ("Move the puck to the position (4.0, 88.2, 12.5) cm.", GOAL, [4.0, 88.2, 12.5]),
    ("Place the puck at the point (4.0 cm, 88.2 cm, 12.5 cm).", GOAL, [4.0, 88.2, 12.5]),
    ("Pick and place the puck at x 4, y 88, z 12 centimetres.", GOAL, [4.0, 88.0, 12.0]),
    ("Transfer the puck to coordinates x 4, y 88, z 12 (in cm).", GOAL, [4.0, 88.0, 12.0]),
    ("Raise the puck to a height of 12 cm at x 4 cm, y 88 cm.", GOAL, [4.0, 88.0, 12.0]),
    ("Take the puck to 4 cm across, 88 cm forward and 12 cm up.", GOAL, [4.0, 88.0, 12.0]),
    ("Clutch the puck and ferry it to x=4cm, y=88cm, z=12cm.", GOAL, [4.0, 88.0, 12.0]),
    ("Place the puck at x = 0.04 m, y = 0.88 m, z = 0.12 m.", GOAL, [4.0, 88.0, 12.0]),
    ("Place the puck at x = 40 mm, y = 880 mm, z = 120 mm.", GOAL, [4.0, 88.0, 12.0]),
    ("measured in centimetres as x 4, y 88, z 12", GOAL, [4.0, 88.0, 12.0]),
    ("At x 4 cm and z 12 cm", GOAL, [4.0, math.nan, 12.0]),
    ("Pick up the puck and place it.", GOAL, [math.nan, math.nan, math.nan]),
    ("Put it at y 85 cm, x 2 cm, z 10 cm", GOAL, [2.0, 85.0, 10.0]),
    ("Run forward as fast as possible.", DIRECTION, [1.0]),
    ("Go forwards at top speed", DIRECTION, [1.0]),
    ("RUN FORWARD!", DIRECTION, [1.0]),
    ("Sprint straight ahead.", DIRECTION, [1.0]),
    ("Keep going onward; never stop.", DIRECTION, [1.0]),
    ("Dash to the front, nose-first.", DIRECTION, [1.0]),
    ("Charge head first", DIRECTION, [1.0]),
    ("Run the way the cheetah's head points", DIRECTION, [1.0]),
    ("Move along +x", DIRECTION, [1.0]),
    ("Move toward positive x.", DIRECTION, [1.0]),
    ("fast-forward, full speed", DIRECTION, [1.0]),
    ("Run backward at full speed.", DIRECTION, [-1.0]),
    ("backwards, as fast as you can", DIRECTION, [-1.0]),
    ("Sprint in reverse at full speed.", DIRECTION, [-1.0]),
    ("Reverse as fast as you can", DIRECTION, [-1.0]),
    ("Move rearward quickly", DIRECTION, [-1.0]),
    ("Make for the rear, tail-first.", DIRECTION, [-1.0]),
    ("Cover as much ground behind you as you can", DIRECTION, [-1.0]),
    ("Head toward -x", DIRECTION, [-1.0]),
    ("Head toward \u2212x", DIRECTION, [-1.0]),  # the minus sign
    ("Go toward negative x", DIRECTION, [-1.0]),
    ("Run the opposite way the cheetah faces", DIRECTION, [-1.0]),  # one phrase, not also "the way it faces"
    ("Go ahead and run backward", DIRECTION, [-1.0]),  # "go ahead and" is not a direction
    ("Leave the start line behind you, full speed", DIRECTION, [math.nan]),  # nor "leave ... behind"
    ("Do a backflip", DIRECTION, [math.nan]),  # whole words: "back" in "backflip" is not backward
    ("Head out and turn back", DIRECTION, [math.nan]),  # "head" the verb, "turn back": neither counts
    ("Run along the x-axis", DIRECTION, [math.nan]),  # "x-axis" is no sign
    ("Run as fast as you can.", DIRECTION, [math.nan]),
    ("Run forward at 1.5 m/s.", DIRECTION, [1.0]),  # a number beside it is not read by a direction slot
    ("Don't run backward, run forward.", DIRECTION, [1.0]),  # a negated phrase is taken out
    ("Run backward, not forward.", DIRECTION, [-1.0]),
    ("Go forwards, never in reverse.", DIRECTION, [1.0]),
    ("Run forward rather than backward", DIRECTION, [1.0]),
    ("Sprint ahead instead of in reverse", DIRECTION, [1.0]),
    ("It shouldn't go forward; run in reverse.", DIRECTION, [-1.0]),
    ("don't go backwards", DIRECTION, [math.nan]),  # only a negated one: no direction
    ("Never stop running forward.", DIRECTION, [1.0]),  # a negator two words away negates the verb
]


@pytest.mark.parametrize("sentence, slots, expected", CASES)
def test_parser_table(sentence, slots, expected):
    np.testing.assert_allclose(read_slots(sentence, slots), expected, atol=1e-3, equal_nan=True)


def test_the_table_is_at_least_forty_cases():
    assert len(CASES) >= 40


@pytest.mark.parametrize("sentence, slots, message", [
    ("Run at 1..5 m/s", SPEED, "malformed number '1..5'"),
    ("Run at 1.2.3 m/s", SPEED, "malformed number"),
    ("Run at 1 m/s, then 2 m/s", SPEED, "two different velocity values (1 and 2)"),
    ("Walk at 30 degrees or 60 degrees", HEADING, "two different heading values"),
    ("Run backward, then forward", DIRECTION, "two different direction values (backward and forward)"),
    ("Sprint ahead, then in reverse", DIRECTION, "two different direction values (ahead and in reverse)"),
])
def test_bad_numbers_are_one_line_errors(sentence, slots, message):
    with pytest.raises(QuantityError, match=message.replace("(", r"\(").replace(")", r"\)")) as err:
        read_slots(sentence, slots)
    assert "\n" not in str(err.value)


def test_kinds_and_labels():
    (q,) = parse_quantities("Run at 18 km/h")
    assert (q.kind, q.label, round(q.value, 6)) == ("speed", "", 5.0)
    x, y, z = parse_quantities("Place it at (1, 2, 3) cm")
    assert [q.kind for q in (x, y, z)] == ["length"] * 3 and [q.value for q in (x, y, z)] == [0.01, 0.02, 0.03]
    assert parse_quantities("pick one puck and place it") == []  # number words count only with a unit


@pytest.mark.parametrize("suite_name", ["cheetah-vel", "ant-dir", "ml1-pick-place"])
def test_every_description_of_every_level_gives_its_goal(suite_name):
    suite = get_suite(suite_name)
    for task in suite.task_names[::4]:
        goal = np.atleast_1d(np.asarray(suite.goal(task), np.float64))
        want = np.round(goal * 100.0, 1) if suite_name == "ml1-pick-place" else goal
        for level in ("l0", "l0_test", "l1", "l2"):
            for text in suite.descriptions(task, level):
                np.testing.assert_allclose(read_slots(text, suite.quantity_slots), want, atol=0.051, err_msg=text)


def test_every_training_sentence_of_cheetah_dir_gives_its_direction():
    """The training (L0) lists only: the held-out lists stay unread, so the lexicon is not fitted to them."""
    suite = get_suite("cheetah-dir")
    for task, want in (("dir+1", 1.0), ("dir-1", -1.0)):
        for text in suite.descriptions(task, "l0"):
            assert read_slots(text, suite.quantity_slots)[0] == want, text


def test_direction_features_are_a_presence_bit_and_the_sign():
    f = features(np.array([[1.0], [-1.0], [np.nan]]), DIRECTION)
    assert f.shape == (3, feature_dim(DIRECTION)) == (3, 2)
    np.testing.assert_array_equal(f, [[1, 1], [1, -1], [0, 0]])  # absent: all zeros, as every other kind
    assert describe(np.array([-1.0]), DIRECTION) == "direction -1 (backward)"
    assert describe(np.array([1.0]), DIRECTION) == "direction +1 (forward)"
    assert describe(np.array([np.nan]), DIRECTION) == "direction none"
    assert outside_range(np.array([-1.0]), fitted_slots(DIRECTION, ["Run forward"])) == []


def test_features_fourier_presence_and_angles():
    slot = (QuantitySlot("velocity", "speed", "m/s", low=0.0, high=2.0),)
    f = features(np.array([[1.0], [np.nan]]), slot)
    assert f.shape == (2, feature_dim(slot)) == (2, 10)
    np.testing.assert_allclose(f[0, :2], [1.0, 0.5])
    np.testing.assert_allclose(f[0, 2], math.sin(math.pi * 0.5), atol=1e-7)
    assert not f[1].any()  # absent: all zeros, presence bit 0
    a = features(np.array([[0.0], [360.0], [90.0]]), HEADING)
    np.testing.assert_allclose(a[0], a[1], atol=1e-6)  # 0 and 360 degrees are one heading
    np.testing.assert_allclose(a[2, [1, 5]], [0.0, 1.0], atol=1e-7)  # cos 90, sin 90


def test_fitted_slots_take_the_training_range_and_flag_what_lies_outside():
    slots = fitted_slots(SPEED, ["Run at 0.5 m/s", "Run at 2.5 m/s", "Run at 1 m/s"])
    assert (slots[0].low, slots[0].high) == (0.5, 2.5)
    assert outside_range(np.array([3.5]), slots) == ["velocity 3.5 m/s is outside the training range 0.5..2.5 m/s: "
                                                      "the policy acts as for 2.5 m/s"]
    assert outside_range(np.array([1.0]), slots) == []
    # beyond the range the features saturate at its edge (the fastest trained speed), inside they do not
    np.testing.assert_array_equal(features(np.array([[3.5]]), slots), features(np.array([[2.5]]), slots))
    np.testing.assert_array_equal(features(np.array([[0.1]]), slots), features(np.array([[0.5]]), slots))
    assert not np.array_equal(features(np.array([[2.4]]), slots), features(np.array([[2.5]]), slots))
    with pytest.raises(TenetError, match="no training sentence names the velocity"):
        fitted_slots(SPEED, ["Run fast"])


def test_spec_round_trip_and_a_newer_spec_is_refused():
    slots = fitted_slots(GOAL, ["x 1 cm, y 80 cm, z 5 cm", "x -2 cm, y 90 cm, z 30 cm"])
    assert spec_from_dict(spec_to_dict(slots)) == slots
    with pytest.raises(TenetError, match="upgrade TeNet"):
        spec_from_dict({**spec_to_dict(slots), "format_version": 99})


def test_a_direction_spec_is_version_2_and_the_older_kinds_stay_version_1(monkeypatch):
    """A spec is written at the lowest version that reads it: an older TeNet (version 1) loads the
    older kinds' checkpoints as before and refuses a direction with its one-line "upgrade TeNet"."""
    slots = fitted_slots(DIRECTION, ["Run forward", "Run backward"])
    assert (slots[0].low, slots[0].high) == (-1.0, 1.0)
    spec = spec_to_dict(slots)
    assert spec["format_version"] == 2 and spec_from_dict(spec) == slots
    for old in (SPEED, HEADING, GOAL):
        assert spec_to_dict(old)["format_version"] == 1
    monkeypatch.setattr(quantities, "FORMAT_VERSION", 1)  # what a reader from before directions says
    with pytest.raises(TenetError, match="cannot read quantities of format 2 .* upgrade TeNet") as err:
        spec_from_dict(spec)
    assert "\n" not in str(err.value)
    assert spec_from_dict(spec_to_dict(HEADING)) == HEADING


def test_a_quantity_hypernetwork_needs_its_features():
    cfg = HyperConfig(embed_dim=8, cond_dim=4, quantity_dim=10)
    from tenet.policy import PolicySpec

    model = TeNet(PolicySpec(obs_dim=3, act_dim=2, hidden=(4,)), cfg)
    z = torch.zeros(2, 8)
    with pytest.raises(TenetError, match="quantity features"):
        model(z)
    theta, _ = model(z, torch.zeros(2, 10))
    assert theta.shape == (2, model.spec.param_count)


def test_train_with_quantities_records_them_and_reads_them_back(tmp_path, monkeypatch):
    """A short ML1 run with --quantities on: the checkpoint records the fitted slots, reads the
    numbers of any sentence, and two held-out goals give two different policies."""
    from tenet.cli.train import main as train_main

    out = tmp_path / "q.safetensors"
    tasks = "pick-place-goal-00,pick-place-goal-01,pick-place-goal-02"
    with pytest.raises(SystemExit) as code:
        train_main(["--suite", "ml1-pick-place", "--tasks", tasks, "--episodes", "1", "--steps", "20",
                    "--eval-every", "0", "--no-progress", "--workers", "1", "--quantities", "on", "--out", str(out)])
    assert code.value.code == 0
    ckpt = load_checkpoint(out)
    assert [s.name for s in ckpt.quantity_slots] == ["x", "y", "z"]
    assert ckpt.config["train_args"]["quantities"] == "on"
    assert ckpt.model.cfg.quantity_dim == feature_dim(ckpt.quantity_slots) == 30
    np.testing.assert_allclose(ckpt.quantities("Place the puck at x = 1 cm, y = 85 cm, z = 10 cm."), [1, 85, 10])
    sentences = ["Place the puck at x = 1 cm, y = 85 cm, z = 10 cm.", "Place the puck at x = -5 cm, y = 88 cm, z = 25 cm."]
    z = np.repeat(ckpt.train_embeddings[:1], 2, axis=0)  # the same embedding: only the numbers differ
    theta = ckpt.instantiate(z, sentences)
    assert np.abs(theta[0] - theta[1]).max() > 0
    with pytest.raises(TenetError, match="give the sentences too"):
        ckpt.instantiate(z)
    np.testing.assert_array_equal(sentence_features(sentences, ckpt.quantity_slots).shape, (2, 30))


def test_a_cheetah_dir_run_with_quantities_on_reads_the_direction(tmp_path):
    """--quantities on is accepted for Cheetah-Dir: the checkpoint records the direction slot, reads
    it from any sentence, and the same embedding gives two policies for the two directions."""
    from tenet.cli.train import main as train_main
    from tenet.experts import mppi

    suite = get_suite("cheetah-dir")
    out = tmp_path / "dir.safetensors"
    with pytest.MonkeyPatch.context() as mp:  # 6-step episodes and a tiny planner: a fraction of a second each
        mp.setenv("TENET_CACHE", str(tmp_path / "cache"))  # its short episodes must not be another test's data
        mp.setattr(suite, "max_steps", 6)
        mp.setitem(mppi.SUITE_CONFIGS, "cheetah-dir", mppi.MPPIConfig(samples=8, horizon=4, iterations=1))
        with pytest.raises(SystemExit) as code:
            train_main(["--suite", "cheetah-dir", "--episodes", "1", "--steps", "4", "--eval-every", "0",
                        "--batch-per-task", "4", "--workers", "1", "--no-progress", "--quantities", "on",
                        "--out", str(out)])
    assert code.value.code == 0
    ckpt = load_checkpoint(out)
    assert ckpt.quantity_slots == (QuantitySlot("direction", "direction", "sign", "", -1.0, 1.0),)
    assert ckpt.config["quantities"]["format_version"] == 2
    assert ckpt.model.cfg.quantity_dim == 2
    assert ckpt.quantities("Sprint in reverse at full speed.")[0] == -1.0
    sentences = ["Run forward.", "Run backward."]
    z = np.repeat(ckpt.train_embeddings[:1], 2, axis=0)  # the same embedding: only the direction differs
    theta = ckpt.instantiate(z, sentences)
    assert np.abs(theta[0] - theta[1]).max() > 0


def test_quantities_on_for_a_suite_without_numbers_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tenet.cli.train", "--suite", "mt10", "--quantities", "on",
                           "--out", str(tmp_path / "x.safetensors")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "carry no quantities" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.safetensors").exists()


def _export(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "tenet.codegen.cli", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=180)


def test_export_prints_and_records_the_quantities_it_read(tmp_path):
    proc = _export(tmp_path, "Walk in the direction of 135 degrees", "--checkpoint", "ant-dir", "-o", "ant.h")
    assert proc.returncode == 0, proc.stderr
    assert "quantities read: heading 135 deg" in proc.stdout
    header = (tmp_path / "ant.h").read_text()
    assert " *   Quantities read from the sentence (beside its embedding): heading 135 deg" in header
    missing = _export(tmp_path, "Walk east", "--checkpoint", "ant-dir", "-o", "east.h")
    assert missing.returncode == 0 and "warning: the sentence names no heading" in missing.stderr
    bad = _export(tmp_path, "Walk at 1..5 degrees", "--checkpoint", "ant-dir", "-o", "bad.h")
    assert bad.returncode == 2 and "malformed number '1..5'" in bad.stderr and not (tmp_path / "bad.h").exists()
    assert len(bad.stderr.strip().splitlines()) == 1


def test_a_header_of_a_checkpoint_without_quantities_says_nothing_of_them(tmp_path):
    proc = _export(tmp_path, "open the drawer", "-o", "d.h")
    assert proc.returncode == 0 and "quantities" not in proc.stdout and "Quantities" not in (tmp_path / "d.h").read_text()


@pytest.mark.parametrize("sentence", ["Pick up the puck and place it at x=5.2, y=84.1, z=17.3",
                                      "Pick up the puck and place it at x = 5.2 cm, y = 84.1 cm, z = 17.3 cm"])
def test_the_shipped_ml1_checkpoint_reads_the_goal_of_a_sentence(tmp_path, sentence):
    proc = _export(tmp_path, sentence, "--checkpoint", "ml1-pick-place", "-o", "p.h")
    assert proc.returncode == 0, proc.stderr
    assert "quantities read: x 5.2 cm, y 84.1 cm, z 17.3 cm" in proc.stdout
