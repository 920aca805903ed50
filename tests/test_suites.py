"""Suites: construction, task validation, descriptions, env contract, goal hiding, splits."""

from __future__ import annotations

import pickle
import re
from importlib import resources

import numpy as np
import pytest

from tenet.errors import TenetError
from tenet.experts import make_expert
from tenet.suites import LEVELS, SUITE_NAMES, get_suite
from tenet.suites import metaworld as mw


@pytest.fixture(autouse=True, scope="module")
def _cache(tmp_path_factory):
    # one cache for the module, so each task's goal variations are built once (~1 s per task/seed)
    mp = pytest.MonkeyPatch()
    mp.setenv("TENET_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


def _have(filename: str) -> bool:
    return resources.files("tenet.suites").joinpath("descriptions", filename).is_file()


def test_every_suite_builds_with_the_contract_shape():
    shapes = {"mt10": (39, 4, 500), "mt50": (39, 4, 500), "ml1-pick-place": (39, 4, 500),
              "cheetah-vel": (20, 6, 200), "cheetah-dir": (20, 6, 200), "ant-dir": (27, 8, 200)}
    assert set(SUITE_NAMES) == set(shapes)
    for name in SUITE_NAMES:
        s = get_suite(name)
        assert s.name == name
        assert (s.obs_dim, s.act_dim, s.max_steps) == shapes[name]
        assert len(set(s.task_names)) == len(s.task_names) > 0
        assert set(s.train_tasks) | set(s.test_tasks) <= set(s.task_names)
    assert len(get_suite("mt10").task_names) == 10
    assert len(get_suite("mt50").task_names) == 50
    ml1 = get_suite("ml1-pick-place")
    assert ml1.test_tasks == [f"pick-place-goal-{k}" for k in (11, 17, 25, 36, 41)]
    assert len(ml1.train_tasks) == 45 and not set(ml1.train_tasks) & set(ml1.test_tasks)


def test_unknown_names_are_one_line_errors():
    with pytest.raises(TenetError, match="mt10, mt50, ml1-pick-place"):
        get_suite("mt11")
    s = get_suite("mt10")
    with pytest.raises(TenetError, match="reach-v3"):
        s.check_task("reach-v2")
    with pytest.raises(TenetError):
        s.make_env("assembly-v3", "train", 0)  # an MT50 task is not an MT10 task
    with pytest.raises(TenetError, match="unknown split 'valid'"):
        s.make_env("reach-v3", "valid", 0)
    with pytest.raises(TenetError):
        s.make_env("reach-v3", "train", 50)
    with pytest.raises(TenetError):
        s.descriptions("reach-v3", "l3")
    with pytest.raises(TenetError):
        get_suite("ml1-pick-place").check_task("pick-place-goal-50")


@pytest.mark.skipif(not _have("metaworld.json"), reason="descriptions/metaworld.json not written yet")
def test_mt50_descriptions_exist_and_are_distinct_at_every_level():
    s = get_suite("mt50")
    for level in LEVELS:
        owner: dict[str, str] = {}
        for task in s.task_names:
            texts = s.descriptions(task, level)
            assert texts, (task, level)
            assert all(isinstance(t, str) and t.strip() for t in texts)
            assert len(set(texts)) == len(texts), f"duplicate sentence in {task} {level}"
            for t in texts:
                assert owner.setdefault(t, task) == task, f"{t!r} describes {owner[t]} and {task}"
    # held-out canonical phrasings really are held out
    for task in s.task_names:
        assert not set(s.descriptions(task, "l0")) & set(s.descriptions(task, "l0_test")), task


ML1_FIXTURE = {
    "version": 1, "units": "cm", "placeholders": ["x", "y", "z"],
    "l0": ["Pick up the puck and place it at x {x} cm, y {y} cm, z {z} cm."],
    "l0_test": ["Move the puck to ({x}, {y}, {z}) cm."],
    "l1": ["Put the puck at x={x}cm y={y}cm z={z}cm."],
    "l2": ["The puck belongs at {x}, {y}, {z} centimetres."],
}


def test_ml1_descriptions_carry_the_goal_in_cm(monkeypatch):
    if not _have("ml1-pick-place.json"):
        monkeypatch.setattr(mw, "load_descriptions", lambda name: ML1_FIXTURE)
    s = get_suite("ml1-pick-place")
    for level in LEVELS:
        seen: dict[str, str] = {}
        for task in s.task_names:
            goal_cm = [f"{round(v * 100, 1) + 0.0:.1f}" for v in s.goal(task)]
            for text in s.descriptions(task, level):
                numbers = re.findall(r"-?\d+\.\d", text)
                assert numbers[:3] == goal_cm or all(g in text for g in goal_cm), (text, goal_cm)
                assert seen.setdefault(text, task) == task
    assert s.descriptions("pick-place-goal-00", "l0") != s.descriptions("pick-place-goal-01", "l0")


def _roll(env, n, action=None):
    obs, info = env.reset(seed=0)
    out = [obs]
    for _ in range(n):
        a = env.action_space.sample() if action is None else action
        obs, r, term, trunc, info = env.step(a)
        assert obs.shape == (39,) and obs.dtype == np.float64
        assert info["success"] in (0.0, 1.0) and np.isfinite(r) and term is False
        out.append(obs)
    return np.array(out), trunc


@pytest.mark.parametrize("suite,task", [("mt10", "push-v3"), ("mt50", "assembly-v3"),
                                        ("ml1-pick-place", "pick-place-goal-03")])
def test_envs_step_with_the_policy_observation(suite, task):
    s = get_suite(suite)
    env = s.make_env(task, "train", 2)
    obs, info = env.reset(seed=0)
    assert obs.shape == (s.obs_dim,) and obs.dtype == np.float64
    np.testing.assert_array_equal(obs[0:18], obs[18:36])  # previous frame = current after reset
    traj, _ = _roll(env, 5)
    assert not np.allclose(traj[0, 0:3], traj[-1, 0:3])  # the hand moved
    np.testing.assert_array_equal(traj[-1, 18:36], traj[-2, 0:18])  # frame stacking
    goal = env.goal
    assert np.linalg.norm(goal) > 0.5
    if s.name == "ml1-pick-place":
        assert np.all(traj[:, 36:39] == 0.0)  # hidden from the policy
        np.testing.assert_allclose(goal, s.goal(task))
    else:
        np.testing.assert_allclose(traj[:, 36:39], np.tile(goal, (len(traj), 1)))


def test_episode_truncates_at_500_and_never_raises_early():
    env = get_suite("mt10").make_env("reach-v3", "train", 0)
    env.reset(seed=0)
    truncs = [env.step(np.zeros(4))[3] for _ in range(500)]
    assert truncs[-1] is True and not any(truncs[:-1])
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4))
    env.reset(seed=0)
    assert env.step(np.zeros(4))[3] is False  # reset starts a fresh 500-step budget


def test_train_and_test_variations_differ():
    s = get_suite("mt10")
    for task in ("reach-v3", "pick-place-v3", "door-open-v3"):
        train = np.stack([s.rand_vec(task, "train", v) for v in range(s.n_variations(task, "train"))])
        test = np.stack([s.rand_vec(task, "test", v) for v in range(s.n_variations(task, "test"))])
        assert len(np.unique(train, axis=0)) == 50 and len(np.unique(test, axis=0)) == 50
        dists = np.linalg.norm(train[:, None, :] - test[None, :, :], axis=-1)
        assert dists.min() > 1e-6, task  # no test variation equals a train variation
    env_a = s.make_env("reach-v3", "train", 0)
    env_b = s.make_env("reach-v3", "test", 0)
    assert not np.allclose(env_a.reset(seed=0)[0][36:39], env_b.reset(seed=0)[0][36:39])


def test_val_variations_are_benchmark_seed_2_and_neither_train_nor_test():
    import metaworld

    s = get_suite("mt10")
    for task in ("reach-v3", "door-open-v3"):
        by_split = {split: np.stack([s.rand_vec(task, split, v) for v in range(s.n_variations(task, split))])
                    for split in ("train", "test", "val")}
        mt1 = metaworld.MT1(task, seed=2)  # Meta-World's own draw, not our cached one
        np.testing.assert_array_equal(by_split["val"], [pickle.loads(t.data)["rand_vec"] for t in mt1.train_tasks])
        for other in ("train", "test"):
            dists = np.linalg.norm(by_split["val"][:, None, :] - by_split[other][None, :, :], axis=-1)
            assert dists.min() > 1e-6, (task, other)
    env = get_suite("mt50").make_env("reach-v3", "val", 4)  # MT50 shares MT10's splits
    np.testing.assert_allclose(env.reset(seed=0)[0][36:39], mw.rand_vecs("reach-v3", mw.VAL_SEED)[4][3:6])
    env.close()


def test_val_wide_is_val_then_seeds_3_and_4_and_never_train_or_test():
    s = get_suite("mt50")
    task = "push-back-v3"
    assert s.n_variations(task, "val-wide") == 150
    wide = np.stack([s.rand_vec(task, "val-wide", v) for v in range(150)])
    np.testing.assert_array_equal(wide[:50], mw.rand_vecs(task, mw.VAL_SEED))
    np.testing.assert_array_equal(wide[100:], mw.rand_vecs(task, 4))
    others = np.concatenate([mw.rand_vecs(task, mw.TRAIN_SEED), mw.rand_vecs(task, mw.TEST_SEED)])
    assert np.linalg.norm(wide[:, None, :] - others[None, :, :], axis=-1).min() > 1e-6
    with pytest.raises(TenetError, match="out of range"):
        s.make_env(task, "val-wide", 150)


@pytest.mark.parametrize("name", ["ml1-pick-place", "ml1-pick-place:20", "cheetah-vel", "cheetah-dir", "ant-dir"])
def test_suites_without_a_val_split_refuse_it(name):
    s = get_suite(name)
    task = s.task_names[0]
    for call in (lambda: s.make_env(task, "val", 0), lambda: s.n_variations(task, "val")):
        with pytest.raises(TenetError, match=rf"^suite {name} has no 'val' split \(only train, test\)$"):
            call()
    s.make_env(task, "test", 0).close()  # its own splits still work


def test_rand_vecs_cache_round_trip():
    a = mw.rand_vecs("reach-v3", 0)
    mw.rand_vecs.cache_clear()
    b = mw.rand_vecs("reach-v3", 0)  # now read from the disk cache
    np.testing.assert_array_equal(a, b)


def test_ml1_variations_move_the_object_not_the_goal():
    s = get_suite("ml1-pick-place")
    task = "pick-place-goal-07"
    env = s.make_env(task, "train", 0)
    objs, goals = [], []
    for v in range(6):
        env.set_variation(v)
        obs, _ = env.reset(seed=0)
        objs.append(obs[4:7])
        goals.append(env.goal)
        assert np.linalg.norm(obs[4:6] - env.goal[:2]) >= 0.15 - 1e-3
    assert len(np.unique(np.round(objs, 6), axis=0)) == 6
    np.testing.assert_allclose(goals, np.tile(s.goal(task), (6, 1)))
    # deterministic, and the test split places the puck elsewhere
    np.testing.assert_array_equal(s.rand_vec(task, "train", 3), s.rand_vec(task, "train", 3))
    assert not np.allclose(s.rand_vec(task, "train", 3), s.rand_vec(task, "test", 3))
    # held-out goals are goals the training tasks never use
    train_goals = np.stack([s.goal(t) for t in s.train_tasks])
    for t in s.test_tasks:
        assert np.linalg.norm(train_goals - s.goal(t), axis=1).min() > 1e-6


def test_ml1_expert_sees_the_goal_the_policy_does_not():
    s = get_suite("ml1-pick-place")
    env = s.make_env("pick-place-goal-05", "train", 1)
    obs, _ = env.reset(seed=0)
    expert = make_expert(s, "pick-place-goal-05")
    full = expert.full_obs(obs, env)
    np.testing.assert_allclose(full[36:39], env.goal)
    assert np.all(obs[36:39] == 0.0)
    a = expert.act(obs, env)
    assert a.shape == (4,) and np.all(np.abs(a) <= 1.0)


def _expert_success(env, act, seed: int) -> int | None:
    """Step at which the episode first succeeds, or None within the horizon."""
    obs, _ = env.reset(seed=seed)
    for t in range(env.max_steps):
        obs, _, _, truncated, info = env.step(act(obs))
        if info["success"]:
            return t
        if truncated:
            break
    return None


@pytest.mark.parametrize("suite,task,variation,repaired", [
    # peg-insert-side: the script grasps the peg 2.6 cm below the hand and then pushes down
    # forever; the repaired expert lifts it and inserts it
    ("mt10", "peg-insert-side-v3", 22, "PegInsertSideExpert"),
    # stick-pull: the script's handle stops 12.1 cm from the target (radius 12 cm); the repaired
    # expert pulls the handle onto the target's x-y line
    ("mt50", "stick-pull-v3", 1, "StickPullExpert"),
])
def test_repaired_expert_succeeds_on_a_test_goal_where_the_script_fails(suite, task, variation, repaired):
    from tenet.experts import metaworld

    s = get_suite(suite)
    expert = make_expert(s, task)
    assert isinstance(expert, getattr(metaworld, repaired))
    script = metaworld.MetaWorldExpert(task)
    env = s.make_env(task, "test", variation)
    try:
        assert _expert_success(env, lambda o: script.act(o, env), seed=variation) is None
        assert _expert_success(env, lambda o: expert.act(o, env), seed=variation) is not None
    finally:
        env.close()


@pytest.mark.parametrize("task,split,variation,repaired", [
    # sweep-into: the script's fingers close while descending, land on the cube and press it into
    # the table; the script then never gets low enough and drags the cube away
    ("sweep-into-v3", "train", 3, "SweepIntoExpert"),
    # basketball: the same, the ball pressed from z 0.03 to 0.011
    ("basketball-v3", "train", 8, "BasketballExpert"),
    # soccer: the script's one-axis pushes knock the ball to the table's edge
    ("soccer-v3", "train", 36, "SoccerExpert"),
    # push-back: the script's fast drag leaves the cube behind, its own test lets go, and the hand
    # hovers over the pressed cube to the end
    ("push-back-v3", "train", 6, "PushBackExpert"),
    # disassemble: the script's half-closed fingers take the handle off-centre, the wrench slips
    # out on the way up and falls off its peg
    ("disassemble-v3", "train", 24, "DisassembleExpert"),
])
def test_repaired_expert_succeeds_where_the_script_fails(task, split, variation, repaired):
    """Train variations (where lost demonstrations come from), never the test split."""
    from tenet.experts import metaworld

    s = get_suite("mt50")
    expert = make_expert(s, task)
    assert isinstance(expert, getattr(metaworld, repaired))
    script = metaworld.MetaWorldExpert(task)
    env = s.make_env(task, split, variation)
    try:
        assert _expert_success(env, lambda o: script.act(o, env), seed=variation) is None
        assert _expert_success(env, lambda o: expert.act(o, env), seed=variation) is not None
    finally:
        env.close()


def test_push_back_expert_starts_each_episode_without_the_cube_and_drags_it_in_time():
    """One expert serves a task's episodes in turn (collection): its hold on the cube must not
    leak into the next episode; and on a goal where the script stalls for 300 steps it is done
    within 150."""
    from tenet.experts import metaworld

    s = get_suite("mt50")
    expert = make_expert(s, "push-back-v3")
    script = metaworld.MetaWorldExpert("push-back-v3")
    env = s.make_env("push-back-v3", "train", 2)
    try:
        first = _expert_success(env, lambda o: expert.act(o, env), seed=2)
        assert expert.holding  # it ended the episode holding the cube
        again = _expert_success(env, lambda o: expert.act(o, env), seed=2)
        stalled = _expert_success(env, lambda o: script.act(o, env), seed=2)
    finally:
        env.close()
    assert first == again and first is not None and first < 150 and stalled > 250


def test_disassemble_expert_starts_each_episode_open_and_lifts_only_after_closing():
    """Its grasp counter must not leak into the next episode, and on a goal where the script
    dithers for 180 steps it is done within 100."""
    from tenet.experts import metaworld

    s = get_suite("mt50")
    expert = make_expert(s, "disassemble-v3")
    script = metaworld.MetaWorldExpert("disassemble-v3")
    env = s.make_env("disassemble-v3", "train", 23)
    try:
        first = _expert_success(env, lambda o: expert.act(o, env), seed=23)
        assert expert.grasp_steps > expert.CLOSE_STEPS  # it ended the episode lifting
        again = _expert_success(env, lambda o: expert.act(o, env), seed=23)
        slow = _expert_success(env, lambda o: script.act(o, env), seed=23)
        obs, _ = env.reset(seed=23)
        assert expert.act(obs, env)[3] == -1.0  # fingers open at the start
    finally:
        env.close()
    assert first == again and first is not None and first < 100 and slow > 180


def test_every_other_task_keeps_its_script():
    from tenet.experts.metaworld import MetaWorldExpert

    assert type(make_expert(get_suite("mt10"), "push-v3")) is MetaWorldExpert
    # diagnosed in Dec 2026 but left to their scripts: no clear mechanical fix
    for task in ("box-close-v3",):
        assert type(make_expert(get_suite("mt50"), task)) is MetaWorldExpert


def _final_reach_distance(env, act, seed: int, steps: int) -> float:
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, _, _, _, info = env.step(act(obs))
    return float(info["obj_to_target"])  # reach-v3: gripper centre to goal


def test_repaired_reach_expert_ends_on_the_goal_not_at_the_radius():
    """The script parks the hand on the goal, leaving the gripper's centre 4.5 cm off (the
    success radius is 5 cm); the repaired expert brings the gripper's centre itself there."""
    from tenet.experts.metaworld import MetaWorldExpert, ReachExpert

    s = get_suite("mt10")
    expert = make_expert(s, "reach-v3")
    assert isinstance(expert, ReachExpert)
    script = MetaWorldExpert("reach-v3")
    env = s.make_env("reach-v3", "test", 3)
    try:
        assert 0.04 < _final_reach_distance(env, lambda o: script.act(o, env), seed=3, steps=150) < 0.05
        assert _final_reach_distance(env, lambda o: expert.act(o, env), seed=3, steps=150) < 0.02
    finally:
        env.close()


@pytest.mark.parametrize("task", ["door-close-v3", "door-open-v3"])
def test_expert_leaves_the_observation_it_is_given_untouched(task):
    """These two scripts edit their input in place (door-close shifts the door's position by
    (5, 12, 10) cm); the stored observation is the one the expert was given, so it must survive."""
    s = get_suite("mt50")
    env = s.make_env(task, "train", 0)
    try:
        obs, _ = env.reset(seed=0)
        obs = np.asarray(obs, dtype=np.float64)
        before = obs.copy()
        make_expert(s, task).act(obs, env)
        np.testing.assert_array_equal(obs, before)
    finally:
        env.close()


def test_ml1_takes_a_task_count_and_keeps_the_contract_shape():
    s = get_suite("ml1-pick-place:20")  # more in tests/test_ml1_tasks.py
    assert (s.name, s.obs_dim, s.act_dim, s.max_steps) == ("ml1-pick-place:20", 39, 4, 500)
    assert len(s.train_tasks) == 18 and len(s.test_tasks) == 2
    assert "ml1-pick-place:20" not in SUITE_NAMES and get_suite("ml1-pick-place:50") is get_suite("ml1-pick-place")
