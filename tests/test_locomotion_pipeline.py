"""Locomotion suites through the shared machinery: datasets keep every episode, tenet-eval reports
returns (and Cheetah-Vel velocities), the velocity figure is written.

Episodes are cut to a few steps and MPPI to a tiny budget where an expert runs; evaluation runs
random checkpoints over the real 200-step horizon (fast: no planner involved).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tenet.data import collect, naming, store
from tenet.checkpoint import random_checkpoint
from tenet.errors import TenetError
from tenet.cli.evaluate import main as eval_main
from tenet.evaluate import run_episode
from tenet.suites.metrics import achieved_velocity, heading_error, summarize_returns, walked_heading
from tenet.experts import mppi
from tenet.suites import get_suite

SHAPES = {"cheetah-vel": (20, 6), "cheetah-dir": (20, 6), "ant-dir": (27, 8)}


def run(main, argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return int(exit_info.value.code or 0)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    return tmp_path


@pytest.fixture
def short_expert(monkeypatch):
    """6-step episodes and a tiny MPPI budget, so an expert episode takes a fraction of a second."""
    for name in SHAPES:
        monkeypatch.setattr(get_suite(name), "max_steps", 6)
        monkeypatch.setitem(mppi.SUITE_CONFIGS, name, mppi.MPPIConfig(samples=8, horizon=4, iterations=1))


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    root = tmp_path_factory.mktemp("loco-ckpt")
    return {name: random_checkpoint(root / f"{name}.safetensors", suite=name, obs_dim=o, act_dim=a)
            for name, (o, a) in SHAPES.items()}


# -- datasets ---------------------------------------------------------------------------------------

def test_locomotion_dataset_round_trip_keeps_every_episode(cache, short_expert):
    s = get_suite("cheetah-dir")
    assert s.metric == "return" and s.keeps_failed_episodes and not get_suite("mt10").keeps_failed_episodes
    did = collect.collect(s, 2, 0.2, 5, tasks=["dir-1"], progress=False)
    assert did.startswith("tenet/cheetah-dir-e2-dart0p20-s5-t")
    minari = store.use_local_minari()
    ds = minari.load_dataset(did)
    assert ds.storage.metadata["algorithm_name"] == "mppi+dart0.2"
    eps = list(ds.iterate_episodes())
    shards = store.shard_episodes(naming.shard_dir(s, 2, 0.2, 5) / "dir-1.npz")
    assert len(eps) == len(shards) == 2
    for ep, sh in zip(eps, shards):
        np.testing.assert_array_equal(ep.observations, sh["obs"])
        np.testing.assert_array_equal(ep.actions, sh["action"])
        np.testing.assert_array_equal(ep.infos["label_action"], sh["label"])
        np.testing.assert_array_equal(ep.rewards, sh["reward"])
        assert ep.observations.shape == (7, 20) and ep.actions.shape == (6, 6)
        assert ep.truncations[-1] and not ep.terminations.any()  # 6-step horizon, a cheetah never falls
        assert ep.infos["success"].max() == 0.0
    # executed = clip(label + N(0, 0.2^2)): both stored, both in [-1, 1], and they differ
    lab = np.concatenate([e.infos["label_action"][:-1] for e in eps])
    act = np.concatenate([e.actions for e in eps])
    assert np.all(np.abs(lab) <= 1.0) and np.all(np.abs(act) <= 1.0)
    assert 0.08 < np.abs(lab - act).mean() < 0.25
    # no success anywhere, yet every episode is kept by default (the suite decides) ...
    demos = collect.load_demos(s, 2, 0.2, 5, tasks=["dir-1"], progress=False)
    assert len(demos) == 12 and demos.success_rate == {"dir-1": 0.0}
    np.testing.assert_array_equal(demos.obs, np.concatenate([e.observations[:-1] for e in eps]).astype(np.float32))
    np.testing.assert_array_equal(demos.action, act)
    np.testing.assert_array_equal(demos.label, lab)
    assert demos.mean_return["dir-1"] == pytest.approx(np.mean([e.rewards.sum() for e in eps]))
    # ... and an explicit success filter still drops them all
    assert len(store.read_dataset(did, s, only_success=True)) == 0


def test_collect_cli_uses_the_suite_defaults_and_reports_returns(cache, short_expert, capsys):
    from tenet.cli.collect import main as collect_main

    assert run(collect_main, ["--suite", "ant-dir", "--episodes", "1", "--tasks", "dir-000.0deg",
                              "--workers", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("dataset tenet/ant-dir-e1-dart0p20-s0-t")  # DART 0.2 by default
    assert out[1].startswith("episodes 1 (all kept: return-only suite), steps ")
    name, value = out[-1].split()
    assert name == "dir-000.0deg" and np.isfinite(float(value))


# -- the velocity metric -------------------------------------------------------------------------

def test_achieved_velocity_is_the_mean_of_the_last_20_steps():
    assert achieved_velocity(np.arange(30.0)) == pytest.approx(np.mean(np.arange(10.0, 30.0)))
    assert achieved_velocity([1.0, 2.0, 4.0]) == pytest.approx(7.0 / 3.0)  # short episode: all steps
    with pytest.raises(TenetError):
        achieved_velocity([])


class _ScriptedEnv:
    """A hand-made trajectory: step t reports velocity v[t] and reward -t."""

    def __init__(self, velocities):
        self.v = list(velocities)

    def reset(self, seed=None):
        self.t = 0
        return np.zeros(3), {}

    def step(self, action):
        v = self.v[self.t]
        self.t += 1
        return np.zeros(3), -float(self.t), False, self.t >= len(self.v), {"x_velocity": v, "success": 0.0}


def test_run_episode_scores_a_hand_made_trajectory():
    v = [0.0] * 10 + [2.0] * 10 + [1.0] * 10  # last 20 steps: ten at 2.0, ten at 1.0
    r = run_episode(_ScriptedEnv(v), lambda obs: np.zeros(2), max_steps=200, seed=0, velocity_key="x_velocity")
    assert r["steps"] == 30 and r["return"] == pytest.approx(-sum(range(1, 31)))
    assert r["achieved_velocity"] == pytest.approx(1.5)
    assert "achieved_velocity" not in run_episode(_ScriptedEnv(v), lambda obs: np.zeros(2), 200, 0)
    cell = summarize_returns([{"return": 1.0, "steps": 30, "achieved_velocity": 0.5},
                              {"return": 3.0, "steps": 30, "achieved_velocity": 1.5}], instructed=1.2)
    assert cell["mean_return"] == 2.0 and cell["std_return"] == 1.0
    assert cell["achieved_velocity_mean"] == 1.0 and cell["achieved_velocity_std"] == 0.5
    assert cell["velocity_abs_error"] == pytest.approx((0.7 + 0.3) / 2)


def test_achieved_velocity_is_distance_over_time_in_the_real_env():
    env = get_suite("cheetah-vel").make_env("vel-1.2", "test", 3)
    env.reset()
    xs, vs = [env.unwrapped.data.qpos[0]], []
    for t in range(40):
        _, _, _, _, info = env.step(np.sin(0.7 * t + np.arange(6)))
        xs.append(info["x_position"])
        vs.append(info["x_velocity"])
    dt = env.unwrapped.dt
    assert achieved_velocity(vs) == pytest.approx((xs[-1] - xs[-21]) / (20 * dt), rel=1e-9)


def test_instructed_velocity_is_read_from_the_sentence():
    s = get_suite("cheetah-vel")
    assert s.instructed_velocity("Move forward with target velocity 3.5 m/s") == 3.5
    assert s.instructed_velocity("Go forward at 1.2 metres per second.") == 1.2
    assert s.instructed_velocity("run as fast as you can") is None
    assert s.instructed_velocity("from 1 m/s up to 2 m/s") is None  # ambiguous
    for task in s.test_tasks:  # every shipped phrasing names its own target
        for level in ("l0", "l0_test", "l1", "l2"):
            named = {s.instructed_velocity(t) for t in s.descriptions(task, level)}
            assert len(named) == 1 and named.pop() == pytest.approx(s.goal(task), abs=5e-4)  # 3 decimals


# -- tenet-eval ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("suite,tasks", [("cheetah-vel", "vel-0.6,vel-1.8"), ("cheetah-dir", "dir+1"),
                                         ("ant-dir", "dir-043.2deg")])
def test_eval_reports_returns_per_suite(ckpts, tmp_path, capsys, suite, tasks):
    out = tmp_path / "eval.json"
    argv = ["--checkpoint", str(ckpts[suite]), "--tasks", tasks, "--episodes", "2", "--json", str(out)]
    assert run(eval_main, argv) == 0
    res = json.loads(out.read_text())
    assert res["metric"] == "return" and "mean_success" not in res
    assert res["settings"]["suite"] == suite and res["settings"]["episodes"] == 2
    detail = res["levels"]["L0"]["detail"]
    assert list(detail) == tasks.split(",")
    for task, d in detail.items():
        assert d["episodes"] == 2 and len(d["returns"]) == 2
        assert d["mean_return"] == pytest.approx(np.mean(d["returns"]), abs=1e-3)
        assert d["std_return"] == pytest.approx(np.std(d["returns"]), abs=1e-3)
        assert res["per_task"][task] == d["mean_return"]
        assert 1 <= d["mean_steps"] <= 200
        if suite != "ant-dir":
            assert d["mean_steps"] == 200  # the cheetahs never terminate
    assert res["mean_return"] == pytest.approx(np.mean(list(res["per_task"].values())))
    table = capsys.readouterr().out
    assert all(t in table for t in tasks.split(",")) and "return (mean +- std)" in table
    if suite == "cheetah-vel":
        for task, d in detail.items():
            goal = get_suite(suite).goal(task)
            assert d["instructed_velocity"] == goal
            assert d["velocity_abs_error"] == pytest.approx(
                np.mean(np.abs(np.array(d["achieved_velocities"]) - goal)), abs=1e-3)
        assert res["mean_velocity_abs_error"] == pytest.approx(
            np.mean([d["velocity_abs_error"] for d in detail.values()]))
        assert "achieved v (m/s)" in table
    else:
        assert all("instructed_velocity" not in d for d in detail.values())
    if suite == "ant-dir":
        for task, d in detail.items():
            goal = get_suite(suite).goal(task)
            assert d["instructed_heading"] == goal and len(d["walked_headings"]) == 2
            assert d["heading_abs_error"] == pytest.approx(np.mean(heading_error(d["walked_headings"], goal)), abs=1e-2)
        assert "heading |err| (deg)" in table and "mean_heading_abs_error" in res
    else:
        assert all("instructed_heading" not in d for d in detail.values()) and "heading |err|" not in table


def test_walked_heading_is_the_displacement_direction_and_its_error_wraps():
    assert walked_heading((1.0, 1.0), (1.0, 3.0)) == pytest.approx(90.0)
    assert walked_heading((0.0, 0.0), (-1.0, -1.0)) == pytest.approx(225.0)
    assert walked_heading((0.0, 0.0), (1.0, -1e-9)) == pytest.approx(360.0)  # just below east: [0, 360)
    np.testing.assert_allclose(heading_error([350.0, 10.0, 180.0, 90.0], 5.0), [15.0, 5.0, 175.0, 85.0])
    assert heading_error([185.0], 5.0)[0] == pytest.approx(180.0)


def test_run_episode_measures_the_walked_heading_in_the_real_env():
    env = get_suite("ant-dir").make_env("dir-043.2deg", "test", 0)
    xy = []

    def push(obs):  # record where the torso is before each action: the steps' infos should agree
        xy.append(env.unwrapped.data.qpos[:2].copy())
        return np.sin(0.9 * len(xy) + np.arange(8)).astype(np.float32)

    r = run_episode(env, push, max_steps=40, seed=0, track_heading=True)
    xy.append(env.unwrapped.data.qpos[:2].copy())
    assert r["walked_heading"] == pytest.approx(walked_heading(xy[1], xy[-1]), abs=1e-9)


def test_eval_out_of_distribution_instruction(ckpts, tmp_path):
    out = tmp_path / "ood.json"
    argv = ["--checkpoint", str(ckpts["cheetah-vel"]), "--instruction", "Move forward with target velocity 3.5 m/s",
            "--task", "vel-1.2", "--episodes", "1", "--json", str(out)]
    assert run(eval_main, argv) == 0
    res = json.loads(out.read_text())
    d = res["levels"]["custom"]["detail"]["vel-1.2"]
    assert d["instructed_velocity"] == 3.5  # scored against what the sentence asked for
    assert d["velocity_abs_error"] == pytest.approx(abs(d["achieved_velocities"][0] - 3.5), abs=1e-3)
    assert res["settings"]["instruction"] == "Move forward with target velocity 3.5 m/s"


def test_eval_plot_writes_the_velocity_figure(ckpts, tmp_path):
    pytest.importorskip("matplotlib")
    png, out = tmp_path / "velocity.png", tmp_path / "v.json"
    argv = ["--checkpoint", str(ckpts["cheetah-vel"]), "--tasks", "vel-0.6,vel-1.2", "--episodes", "2",
            "--plot", str(png), "--json", str(out)]
    assert run(eval_main, argv) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert not list(tmp_path.glob(".*.tmp"))
    res = json.loads(out.read_text())
    ood = res["levels"]["L0"]["extrapolation"]["vel-3.5"]
    assert ood["instructed_velocity"] == 3.5 and ood["episodes"] == 2
    assert set(res["per_task"]) == {"vel-0.6", "vel-1.2"}  # the OOD cell is not in the means
    from tenet.recipes.plot import velocity_points

    pts = velocity_points(res)["L0"]
    assert [p["instructed"] for p in pts] == [0.6, 1.2, 3.5] and [p["ood"] for p in pts] == [False, False, True]


@pytest.mark.parametrize("suite,extra,message", [
    ("ant-dir", ["--plot", "v.png"], "cheetah-vel only"),
    ("cheetah-vel", ["--plot", "v.jpg"], "must end in"),
    ("cheetah-vel", ["--plot", "/no/such/dir/v.png"], "does not exist"),
    ("cheetah-dir", ["--ood-velocity", "3.5"], "for cheetah-vel"),
    ("cheetah-vel", ["--ood-velocity", "-1"], "positive"),
])
def test_bad_plot_requests_fail_before_evaluating(ckpts, tmp_path, monkeypatch, capsys, suite, extra, message):
    monkeypatch.chdir(tmp_path)
    assert run(eval_main, ["--checkpoint", str(ckpts[suite]), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not list(tmp_path.iterdir())


# -- training -------------------------------------------------------------------------------------

def test_train_on_a_return_suite_collects_and_scores_by_return(cache, short_expert, tmp_path):
    from tenet.checkpoint import load_checkpoint
    from tenet.cli.train import main as train_main

    out = tmp_path / "cheetah-dir.safetensors"
    assert run(train_main, ["--suite", "cheetah-dir", "--episodes", "1", "--steps", "4", "--eval-every", "2",
                            "--eval-episodes", "1", "--batch-per-task", "4", "--workers", "1", "--no-progress",
                            "--out", str(out)]) == 0
    ckpt = load_checkpoint(out)
    assert (ckpt.spec.obs_dim, ckpt.spec.act_dim) == SHAPES["cheetah-dir"] and ckpt.suite == "cheetah-dir"
    history = ckpt.metrics["history"]
    quick = [h["eval/return"] for h in history if "eval/return" in h]
    assert quick and all(np.isfinite(quick)) and not any("eval/success" in h for h in history)
    assert set(ckpt.metrics["expert_return"]) == {"dir+1", "dir-1"}


def test_guided_rounds_collect_with_the_last_policy_and_refit(cache, short_expert, tmp_path):
    from tenet.checkpoint import load_checkpoint
    from tenet.cli.train import main as train_main

    out = tmp_path / "cd.safetensors"
    argv = ["--suite", "cheetah-dir", "--episodes", "1", "--steps", "3", "--eval-every", "0", "--batch-per-task", "4",
            "--workers", "1", "--no-progress", "--guided-rounds", "2", "--guided-episodes", "1", "--guided-keep", "1",
            "--out", str(out)]
    assert run(train_main, argv) == 0
    r0, r1 = load_checkpoint(tmp_path / "cd.round0.safetensors"), load_checkpoint(tmp_path / "cd.round1.safetensors")
    final = load_checkpoint(out)
    assert "guided_round" not in r0.metrics and r1.metrics["guided_round"] == 1 and final.metrics["guided_round"] == 2
    assert r1.metrics["guide"] != final.metrics["guide"]  # each round is steered by the previous fit
    assert final.metrics["datasets"] == [f"tenet/cheetah-dir-e1-dart0p20-s2-g{final.metrics['guide']}-v0"]
    guided = sorted(p.name for p in (cache / "demos").iterdir() if "-g" in p.name)
    assert guided == [f"cheetah-dir-e1-dart0p20-s{k}-g{m.metrics['guide']}-v0" for k, m in ((1, r1), (2, final))]
    assert final.metrics["demo_states"] == 2 * 6  # one 6-step episode per task: only the last round kept
    # Fits are deterministic, so a re-run finds the same guides and their cached data (no new shard).
    shards = {p: p.stat().st_mtime_ns for p in (cache / "demos").glob("*-g*/*.npz")}
    assert len(shards) == 4
    assert run(train_main, argv) == 0
    assert load_checkpoint(out).metrics["guide"] == final.metrics["guide"]
    assert {p: p.stat().st_mtime_ns for p in (cache / "demos").glob("*-g*/*.npz")} == shards


def test_guided_rounds_need_a_planning_expert(capsys):
    from tenet.cli.train import main as train_main

    assert run(train_main, ["--suite", "mt10", "--guided-rounds", "1"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--guided-rounds needs a planning expert" in err[0]


def test_the_figure_marks_the_largest_target_the_checkpoint_was_trained_on():
    from types import SimpleNamespace

    from tenet.evaluate import trained_tasks

    suite = get_suite("cheetah-vel")
    subset = SimpleNamespace(train_text_tasks=["vel-1.5", "vel-0.075", "vel-1.5"])
    assert trained_tasks(subset, suite) == ["vel-0.075", "vel-1.5"]  # suite order, once each
    assert trained_tasks(SimpleNamespace(train_text_tasks=[]), suite) == list(suite.train_tasks)


def test_guided_steps_lengthen_only_the_guided_fits(cache, short_expert, tmp_path):
    from tenet.checkpoint import load_checkpoint
    from tenet.cli.train import main as train_main

    out = tmp_path / "cd.safetensors"
    assert run(train_main, ["--suite", "cheetah-dir", "--episodes", "1", "--steps", "3", "--eval-every", "0",
                            "--batch-per-task", "4", "--workers", "1", "--no-progress", "--guided-rounds", "1",
                            "--guided-episodes", "1", "--guided-steps", "7", "--out", str(out)]) == 0
    r0, final = load_checkpoint(tmp_path / "cd.round0.safetensors"), load_checkpoint(out)
    assert r0.metrics["history"][-1]["step"] == 2 and final.metrics["history"][-1]["step"] == 6
    assert run(train_main, ["--suite", "cheetah-dir", "--guided-rounds", "1", "--guided-steps", "-1"]) == 2


def test_guided_iterations_reach_the_planner_and_name_the_data(cache, short_expert, tmp_path, monkeypatch):
    from tenet.checkpoint import load_checkpoint
    from tenet.recipes.guided import guide_from_checkpoint
    from tenet.text import load_encoder
    from tenet.cli.train import main as train_main

    planned = []  # prior_iterations of every guided expert built (collection runs inline: --workers 1)
    original = mppi.MPPIExpert.__init__

    def spy(self, config=mppi.MPPIConfig(), prior=None):
        original(self, config, prior)
        if prior is not None:
            planned.append(config.prior_iterations)

    monkeypatch.setattr(mppi.MPPIExpert, "__init__", spy)
    out = tmp_path / "cd.safetensors"
    assert run(train_main, ["--suite", "cheetah-dir", "--episodes", "1", "--steps", "3", "--eval-every", "0",
                            "--batch-per-task", "4", "--workers", "1", "--no-progress", "--guided-rounds", "1",
                            "--guided-episodes", "1", "--guided-iterations", "3", "--out", str(out)]) == 0
    assert planned == [3, 3]  # one guided expert per task, each planning 3 iterations per step
    suite, r0 = get_suite("cheetah-dir"), tmp_path / "cd.round0.safetensors"
    tasks = list(suite.train_tasks)
    tag = load_checkpoint(out).metrics["guide"]
    assert guide_from_checkpoint(r0, suite, tasks, load_encoder(), iterations=3).tag == tag
    one = guide_from_checkpoint(r0, suite, tasks, load_encoder())
    assert one.tag != tag and one.iterations == 1  # other labels, so another dataset name
    assert run(train_main, ["--suite", "cheetah-dir", "--guided-rounds", "1", "--guided-iterations", "0"]) != 0


def test_guided_from_continues_from_a_checkpoint_without_round_zero(cache, short_expert, tmp_path, capsys):
    from tenet.checkpoint import load_checkpoint
    from tenet.recipes.guided import guide_from_checkpoint
    from tenet.text import load_encoder
    from tenet.cli.train import main as train_main

    common = ["--suite", "cheetah-dir", "--episodes", "1", "--steps", "3", "--eval-every", "0", "--batch-per-task", "4",
              "--workers", "1", "--no-progress"]
    start = tmp_path / "start.safetensors"
    assert run(train_main, common + ["--out", str(start)]) == 0
    plain = {p.name for p in (cache / "demos").iterdir()}
    out = tmp_path / "more.safetensors"
    assert run(train_main, common + ["--guided-from", str(start), "--guided-rounds", "1", "--guided-episodes", "1",
                                     "--out", str(out)]) == 0
    final = load_checkpoint(out)
    assert not (tmp_path / "more.round0.safetensors").exists()  # no plain fit: the start checkpoint steers round 1
    suite = get_suite("cheetah-dir")
    assert final.metrics["guide"] == guide_from_checkpoint(start, suite, list(suite.train_tasks), load_encoder()).tag
    assert final.metrics["guided_from"] == str(start) and final.metrics["guided_round"] == 1
    new = {p.name for p in (cache / "demos").iterdir()} - plain
    assert new == {f"cheetah-dir-e1-dart0p20-s1-g{final.metrics['guide']}-v0"}  # only the guided round's data
    capsys.readouterr()
    assert run(train_main, common + ["--guided-from", str(start)]) != 0  # no guided rounds to steer
    missing = str(tmp_path / "missing.safetensors")
    assert run(train_main, common + ["--guided-from", missing, "--guided-rounds", "1"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--guided-from needs --guided-rounds" in err[0] and "missing.safetensors" in err[1]


def test_rotate_fits_every_heading_on_all_states_and_only_where_the_symmetry_holds(cache, short_expert, tmp_path,
                                                                                    capsys):
    from tenet.checkpoint import load_checkpoint
    from tenet.cli.train import main as train_main

    out = tmp_path / "ant.safetensors"
    tasks = "dir-000.0deg,dir-036.0deg,dir-072.0deg"
    assert run(train_main, ["--suite", "ant-dir", "--tasks", tasks, "--episodes", "1", "--steps", "3", "--rotate",
                            "--eval-every", "0", "--batch-per-task", "4", "--workers", "1", "--no-progress",
                            "--out", str(out)]) == 0
    metrics = load_checkpoint(out).metrics
    assert metrics["demo_states"] == 3 * metrics["source_states"] and metrics["source_states"] > 0
    assert load_checkpoint(out).config["train_args"]["rotate"] is True
    capsys.readouterr()
    assert run(train_main, ["--suite", "cheetah-dir", "--rotate", "--out", str(tmp_path / "cd.safetensors")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rotate needs a suite whose task is a heading" in err[0]
    assert not (tmp_path / "cd.safetensors").exists()
