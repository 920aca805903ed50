"""ML1 Pick-Place with N tasks (`--suite ml1-pick-place:N`): N = 50 unchanged, sampled goals otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from tenet.cli.train import main as train_main
from tenet.data.collect import collect, load_demos
from tenet.data.naming import dataset_id, shard_dir, suite_slug
from tenet.errors import TenetError
from tenet.quantities import read_slots
from tenet.suites import get_suite
from tenet.suites import metaworld as mw


def test_n50_is_the_plain_suite():
    plain = get_suite("ml1-pick-place")
    assert get_suite("ml1-pick-place:50") is plain
    assert plain.name == "ml1-pick-place"
    assert plain.task_names == [f"pick-place-goal-{k:02d}" for k in range(50)]
    assert plain.test_tasks == [f"pick-place-goal-{k}" for k in (11, 17, 25, 36, 41)]
    assert len(plain.train_tasks) == 45
    assert dataset_id(plain, 40) == "tenet/ml1-pick-place-e40-dart0p00-s0-v1"  # existing caches still match


def test_n100_splits_90_10_deterministically():
    s = get_suite("ml1-pick-place:100")
    assert s.name == "ml1-pick-place:100" and len(s.task_names) == len(set(s.task_names)) == 100
    assert len(s.train_tasks) == 90 and len(s.test_tasks) == 10
    assert not set(s.train_tasks) & set(s.test_tasks)
    again = mw.ML1PickPlaceSuite(100)  # a fresh instance, not the registry's cached one
    assert again.task_names == s.task_names and again.test_tasks == s.test_tasks
    np.testing.assert_array_equal([again.goal(t) for t in again.task_names], [s.goal(t) for t in s.task_names])
    # one stream: N's goals are the first N of any larger N (the scaling study's sets are nested)
    np.testing.assert_array_equal(mw.sampled_goals(100), mw.sampled_goals(400)[:100])


def test_sampled_goals_lie_in_the_goal_space_and_are_distinct():
    low, high = mw.ml1_goal_space()
    np.testing.assert_allclose(low, [-0.1, 0.8, 0.05])  # Meta-World's pick-place-v3 goal_low / goal_high
    np.testing.assert_allclose(high, [0.1, 0.9, 0.3])
    goals = mw.sampled_goals(1600)
    assert np.all(goals >= low - 1e-12) and np.all(goals <= high + 1e-12)
    mm = np.round(goals * 1000).astype(int)
    np.testing.assert_allclose(goals * 1000, mm, atol=1e-9)  # on the millimetre grid
    assert len({tuple(g) for g in mm}) == 1600
    # spread over the whole box, not a corner of it
    assert np.all(goals.min(0) < low + 0.1 * (high - low)) and np.all(goals.max(0) > high - 0.1 * (high - low))


def test_sentences_name_each_goal_and_the_quantities_parser_reads_it_back():
    s = get_suite("ml1-pick-place:100")
    for task in s.task_names[::7]:
        want = np.round(s.goal(task) * 100.0, 1)
        for level in ("l0", "l0_test", "l1", "l2"):
            texts = s.descriptions(task, level)
            assert texts
            for text in texts:
                np.testing.assert_allclose(read_slots(text, s.quantity_slots), want, atol=1e-9, err_msg=text)


def test_the_env_puts_the_goal_where_the_sentence_says():
    s = get_suite("ml1-pick-place:100")
    task = s.test_tasks[0]
    env = s.make_env(task, "test", 3)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(env.goal, s.goal(task))
    assert np.all(obs[36:39] == 0.0)  # still hidden
    assert np.linalg.norm(obs[4:6] - s.goal(task)[:2]) >= 0.15 - 1e-6
    env.close()


def test_dataset_names_distinguish_n():
    names = {dataset_id(get_suite(n), 40) for n in ("ml1-pick-place", "ml1-pick-place:100", "ml1-pick-place:400")}
    assert len(names) == 3 and "tenet/ml1-pick-place-n400-e40-dart0p00-s0-v1" in names
    # the shards are shared by every sampled N (test_a_smaller_n_assembles_from_a_larger_ns_shards)
    assert shard_dir(get_suite("ml1-pick-place:100"), 40).name == "ml1-pick-place-nsampled-e40-dart0p00-s0-v1"
    assert shard_dir(get_suite("ml1-pick-place:400"), 40) == shard_dir(get_suite("ml1-pick-place:100"), 40)
    assert shard_dir(get_suite("ml1-pick-place"), 40).name == "ml1-pick-place-e40-dart0p00-s0-v1"  # N = 50: its own
    assert suite_slug("ml1-pick-place:100") == "ml1-pick-place-n100" and suite_slug("mt10") == "mt10"


def test_a_smaller_n_assembles_from_a_larger_ns_shards(tmp_path, monkeypatch):
    """Task k is the same episode under any sampled N: a shard collected for N = 20 is what N = 10
    collects itself, so the scaling study collects its largest N once."""
    small, large = get_suite("ml1-pick-place:10"), get_suite("ml1-pick-place:20")
    task = small.train_tasks[1]
    assert large.goal(task).tolist() == small.goal(task).tolist()
    shards = {}
    for suite, where in ((small, "own"), (large, "shared")):
        monkeypatch.setenv("TENET_CACHE", str(tmp_path / where))
        collect(suite, 1, 0.1, 3, tasks=[task], progress=False)
        shards[where] = (shard_dir(suite, 1, 0.1, 3) / f"{task}.npz").read_bytes()
    assert shards["shared"] == shards["own"]  # the same bytes: N is not part of the episode
    # with only N = 20's collection in the cache, N = 10 collects nothing (a worker would fail here)
    monkeypatch.setattr("tenet.data.collect._collect_shards", lambda *a, **k: pytest.fail("collected again"))
    did = collect(small, 1, 0.1, 3, tasks=[task], progress=False)
    assert did == dataset_id(small, 1, 0.1, 3, tasks=[task])
    assert len(load_demos(small, 1, 0.1, 3, tasks=[task], only_success=False).obs) > 0


@pytest.mark.parametrize("name,message", [
    ("ml1-pick-place:9", "10..10000"),
    ("ml1-pick-place:10001", "10..10000"),
    ("ml1-pick-place:0", "10..10000"),
    ("ml1-pick-place:many", "must be an integer"),
    ("mt10:100", "takes no task count"),
    ("ml9:100", "unknown suite"),
])
def test_bad_task_counts_are_refused(name, message):
    with pytest.raises(TenetError, match=message):
        get_suite(name)


def test_tenet_train_refuses_a_bad_count_in_one_line(tmp_path, capsys):
    out = tmp_path / "never.safetensors"
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--suite", "ml1-pick-place:5", "--out", str(out), "--no-progress"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "10..10000" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []
