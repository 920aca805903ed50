"""Demonstrations: expert episodes into Minari and back, DART labels, caching/resume, the CLI."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from tenet.data import collect, naming, store
from tenet.experts import make_expert
from tenet.errors import TenetError
from tenet.suites import get_suite


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    return tmp_path


def _minari_episodes(did):
    minari = store.use_local_minari()
    return list(minari.load_dataset(did).iterate_episodes())


@pytest.mark.parametrize("suite,task", [("mt10", "reach-v3"), ("mt50", "button-press-v3"),
                                        ("ml1-pick-place", "pick-place-goal-00")])
def test_one_expert_episode_round_trips_through_minari(cache, suite, task):
    s = get_suite(suite)
    did = collect.collect(s, 1, 0.0, 0, tasks=[task], progress=False)
    assert did.startswith(f"tenet/{suite}-e1-dart0p00-s0-t") and did.endswith(f"-v{s.dataset_version}")
    assert (cache / "minari" / did / "data" / "main_data.hdf5").is_file()
    shard = store.shard_episodes(naming.shard_dir(s, 1, 0.0, 0) / f"{task}.npz")[0]
    (ep,) = _minari_episodes(did)
    np.testing.assert_array_equal(ep.observations, shard["obs"])  # float64, bit-identical
    np.testing.assert_array_equal(ep.actions, shard["action"])
    np.testing.assert_array_equal(ep.rewards, shard["reward"])
    np.testing.assert_array_equal(ep.infos["label_action"], shard["label"])
    np.testing.assert_array_equal(ep.infos["success"], shard["success"])
    assert set(ep.infos["task_index"]) == {s.task_index(task)} and set(ep.infos["variation"]) == {0}
    T = len(ep.actions)
    assert ep.observations.shape == (T + 1, 39) and ep.infos["label_action"].shape == (T + 1, 4)
    # the expert succeeds and the demo goes on for the suite's post-success steps, then stops
    first = int(np.argmax(ep.infos["success"] > 0))
    assert ep.infos["success"][first] == 1.0 and first > 0
    assert T - first == s.post_success_steps
    assert ep.terminations[-1] and not ep.terminations[:-1].any() and not ep.truncations.any()
    if suite == "ml1-pick-place":
        assert np.all(ep.observations[:, 36:39] == 0.0)
    demos = collect.load_demos(s, 1, 0.0, 0, tasks=[task], progress=False)
    assert demos.dataset_id == did and demos.success_rate == {task: 1.0}
    np.testing.assert_array_equal(demos.obs, ep.observations[:T].astype(np.float32))
    np.testing.assert_array_equal(demos.label, ep.infos["label_action"][:T].astype(np.float32))
    np.testing.assert_array_equal(demos.action, demos.label)  # no noise: executed = label
    assert demos.obs.dtype == np.float32 and demos.task_index.dtype == np.int64
    assert demos.task_names == s.task_names and np.all(demos.task_index == s.task_index(task))


def test_dart_labels_are_clean_and_clipped_executed_actions_noisy(cache):
    s = get_suite("mt10")
    task = "push-v3"
    did = collect.collect(s, 2, 0.3, 7, tasks=[task], progress=False)
    eps = _minari_episodes(did)
    assert [int(e.infos["variation"][0]) for e in eps] == [0, 1]  # episode k -> variation k mod 50
    expert = make_expert(s, task)
    env = s.make_env(task, "train", 0)
    exceeded = False
    for ep in eps:
        lab, act = ep.infos["label_action"][:-1], ep.actions
        assert np.all(np.abs(lab) <= 1.0) and np.all(np.abs(act) <= 1.0)
        assert np.abs(lab - act).mean() > 0.1  # noise of std 0.3, minus clipping
        # labels are the clean expert action at the stored observation (scripted experts are
        # functions of the observation), not the executed one
        again = np.stack([expert.act(o, env) for o in ep.observations[:-1]]).astype(np.float32)
        np.testing.assert_array_equal(lab, again)
        exceeded |= any(np.abs(expert.act_raw(o, env)).max() > 1.0 for o in ep.observations[:20])
    assert exceeded  # the raw scripted actions do leave [-1, 1], so clipping matters
    # the same seed gives the same noise; another seed does not
    again = collect.collect_task("mt10", task, 1, 0.3, 7)
    assert again["steps"] == len(eps[0].actions)
    r = collect.task_rng(7, task).normal(0.0, 0.3, 4)
    r8 = collect.task_rng(8, task).normal(0.0, 0.3, 4)
    assert not np.allclose(r, r8)


def test_noise_free_meta_world_episodes_replay_on_a_repeated_variation():
    """Why tenet-collect warns past 50 noise-free Meta-World episodes per task: the reset seed does
    not move the objects and the script is deterministic, so the same variation gives the same
    episode; DART noise makes them differ."""
    s = get_suite("mt10")
    task = "reach-v3"
    expert = make_expert(s, task)
    env = s.make_env(task, "train", 3)
    try:
        first, second = (collect.run_episode(env, expert, collect.task_rng(0, task), 0.0, 60, reset_seed=k)
                         for k in (3, 53))
        np.testing.assert_array_equal(first["obs"], second["obs"])
        noisy = collect.run_episode(env, expert, collect.task_rng(0, task), 0.1, 60, reset_seed=53)
        n = min(len(noisy["obs"]), len(first["obs"]))
        assert np.abs(noisy["obs"][1:n] - first["obs"][1:n]).max() > 1e-3
    finally:
        env.close()
    assert s.repeated_episodes(task, 50, 0.0) == 0 and s.repeated_episodes(task, 80, 0.0) == 30
    assert s.repeated_episodes(task, 80, 0.1) == 0
    assert get_suite("cheetah-vel").repeated_episodes("vel-0.075", 80, 0.0) == 0  # resets are seeded there


def test_repeat_warning_names_the_replayed_episodes():
    text = collect.repeat_warning("mt50", 100, 0.0)
    assert "episodes 51-100 of each task replay episodes 1-50" in text and "--dart" in text
    assert collect.repeat_warning("mt50", 100, 0.1) is None
    assert collect.repeat_warning("mt10", 40, 0.0) is None
    assert collect.repeat_warning("ant-dir", 200, 0.0) is None


def test_resume_reuse_and_worker_count_independence(cache):
    s = get_suite("mt10")
    tasks = ["reach-v3", "drawer-close-v3"]
    did = collect.collect(s, 2, 0.1, 3, tasks=tasks, progress=False)
    first = store.read_dataset(did, s, only_success=False)
    shard_dir = naming.shard_dir(s, 2, 0.1, 3)
    kept = shard_dir / "reach-v3.npz"
    mtime = kept.stat().st_mtime_ns

    # an existing dataset id is reused as is (no shards needed)
    (shard_dir / "drawer-close-v3.npz").unlink()
    assert collect.collect(s, 2, 0.1, 3, tasks=tasks, progress=False) == did
    assert not (shard_dir / "drawer-close-v3.npz").exists()

    # interrupted collection: dataset gone, one shard missing -> only that task is redone
    import shutil

    shutil.rmtree(cache / "minari" / did)
    collect.collect(s, 2, 0.1, 3, tasks=tasks, workers=2, progress=False)  # redo with 2 workers
    assert kept.stat().st_mtime_ns == mtime
    second = store.read_dataset(did, s, only_success=False)
    for name in ("obs", "label", "action", "task_index", "episode_index", "variation"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name), err_msg=name)

    # from scratch with 2 workers: identical to the serial run
    shutil.rmtree(cache / "minari" / did)
    shutil.rmtree(shard_dir)
    collect.collect(s, 2, 0.1, 3, tasks=tasks, workers=2, progress=False)
    third = store.read_dataset(did, s, only_success=False)
    for name in ("obs", "label", "action"):
        np.testing.assert_array_equal(getattr(first, name), getattr(third, name), err_msg=name)
    assert not list(cache.glob("minari-tmp-*"))  # temporary roots are cleaned up


def test_dataset_ids_encode_the_setting(cache):
    assert naming.dataset_id("mt10", 40, 0.0, 0) == "tenet/mt10-e40-dart0p00-s0-v3"
    assert naming.dataset_id("mt10", 40, 0.0, 0, tasks=list(get_suite("mt10").task_names)) \
        == "tenet/mt10-e40-dart0p00-s0-v3"
    assert naming.dataset_id("ml1-pick-place", 5, 0.25, 2) == "tenet/ml1-pick-place-e5-dart0p25-s2-v1"
    a = naming.dataset_id("mt10", 40, 0.0, 0, tasks=["reach-v3", "push-v3"])
    b = naming.dataset_id("mt10", 40, 0.0, 0, tasks=["push-v3", "reach-v3"])
    assert a == b != naming.dataset_id("mt10", 40, 0.0, 0, tasks=["reach-v3"])


def test_bad_requests_raise_tenet_error(cache):
    with pytest.raises(TenetError, match="unknown suite"):
        collect.load_demos("mt5", 1, progress=False)
    with pytest.raises(TenetError, match="unknown task"):
        collect.load_demos("mt10", 1, tasks=["reach-v9"], progress=False)
    with pytest.raises(TenetError):
        collect.load_demos("mt10", 0, progress=False)
    with pytest.raises(TenetError):
        collect.load_demos("mt10", 1, dart_sigma=-0.1, progress=False)
    assert not (cache / "demos").exists()  # nothing written for a bad request


def _cli(args, cache):
    env = dict(os.environ, TENET_CACHE=str(cache))
    return subprocess.run([sys.executable, "-c", "from tenet.cli.collect import main; main()", *args],
                          capture_output=True, text=True, env=env, timeout=120)


def test_cli_bad_suite_and_task_exit_2_with_one_line(cache):
    for args, needle in ((["--suite", "mt11"], "unknown suite"),
                         (["--suite", "mt10", "--tasks", "reach-v3,nope"], "unknown task")):
        res = _cli(args, cache)
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("tenet-collect: error: ") and needle in lines[0]
        assert res.stdout == ""


def test_cli_collects_and_reports(cache):
    res = _cli(["--suite", "mt10", "--episodes", "1", "--tasks", "reach-v3", "--workers", "1",
                "--no-progress"], cache)
    assert res.returncode == 0, res.stderr
    out = res.stdout.splitlines()
    assert out[0].startswith("dataset tenet/mt10-e1-dart0p00-s0-t")
    assert out[1].startswith("episodes 1 (1 successful), steps ")
    assert any(line.split() == ["reach-v3", "1.000"] for line in out)


def test_a_task_subset_reuses_the_shards_of_a_larger_collection(cache, monkeypatch):
    s = get_suite("mt10")
    both = collect.collect(s, 1, 0.0, 4, tasks=["reach-v3", "drawer-close-v3"], progress=False)

    def no_collection(*args, **kwargs):
        raise AssertionError("a shard that exists was collected again")

    monkeypatch.setattr(collect, "_collect_shards", no_collection)
    one = collect.collect(s, 1, 0.0, 4, tasks=["drawer-close-v3"], progress=False)
    assert one != both
    a, b = store.read_dataset(both, s, only_success=False), store.read_dataset(one, s, only_success=False)
    sel = a.task_index == s.task_names.index("drawer-close-v3")
    np.testing.assert_array_equal(a.obs[sel], b.obs)
    np.testing.assert_array_equal(a.label[sel], b.label)
