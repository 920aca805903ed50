"""Locomotion envs and suites: Prompt-DT rewards on hand-made states, obs layout, termination,
splits, variations and descriptions."""

from __future__ import annotations

import re

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import tenet.suites.locomotion.suites as L
from tenet.errors import TenetError
from tenet.suites import LEVELS, get_suite

IDS = {"tenet/HalfCheetahVel-v0": 20, "tenet/HalfCheetahDir-v0": 20, "tenet/AntDir-v0": 27}


@pytest.mark.parametrize("env_id,obs_dim", IDS.items())
def test_gym_make_steps_and_truncates_at_200(env_id, obs_dim):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and obs.dtype == np.float64
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space.shape == ((8,) if "Ant" in env_id else (6,))
    for t in range(1, 201):
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape))  # passive: stays healthy
        assert np.isfinite(r) and obs.shape == (obs_dim,)
        if term or trunc:
            break
    assert (t, term, trunc) == (200, False, True)
    assert "success" not in info  # locomotion has returns, not success


def test_module_qualified_id_needs_no_import():
    env = gym.make("tenet.suites.locomotion:tenet/HalfCheetahVel-v0", target_velocity=2.5)
    assert env.unwrapped.target_velocity == 2.5


def _cheetah_state(env):
    """A hand-made mid-stride state: moving forward at ~2 m/s, tilted, legs bent."""
    qpos = np.array([1.5, -0.05, 0.2, 0.3, -0.4, 0.2, -0.3, 0.5, -0.1])
    qvel = np.array([2.0, 0.1, -0.5, 1.0, -2.0, 0.5, 3.0, -1.0, 0.2])
    env.unwrapped.set_state(qpos, qvel)
    return qpos, qvel


def test_cheetah_vel_reward_and_observation_layout():
    env = gym.make("tenet/HalfCheetahVel-v0", target_velocity=1.2)
    env.reset(seed=0)
    u = env.unwrapped
    qpos, qvel = _cheetah_state(env)
    a = np.array([0.5, -1.0, 0.25, 0.0, 0.8, -0.3])
    obs, r, term, trunc, info = env.step(a)
    x1 = u.data.qpos[0]
    v = (x1 - qpos[0]) / 0.05  # dt = 0.01 s x 5 frames
    assert u.dt == pytest.approx(0.05)
    assert abs(v) > 0.5  # the hand-made state really moves
    expected = -abs(v - 1.2) - 0.05 * float(np.sum(a**2))
    assert r == pytest.approx(expected, abs=1e-12)
    assert info["x_velocity"] == pytest.approx(v)
    assert info["reward_forward"] + info["reward_ctrl"] == pytest.approx(r)
    # layout: qpos[1:], qvel, torso body position (frame origin = (rootx, 0, 0.7 + rootz)) as
    # MuJoCo left it after mj_step, i.e. from the positions one physics substep earlier
    np.testing.assert_allclose(obs[:8], u.data.qpos[1:])
    np.testing.assert_allclose(obs[8:17], u.data.qvel)
    np.testing.assert_array_equal(obs[17:20], u.data.body("torso").xpos)
    probe = mujoco.MjData(u.model)
    probe.qpos[:] = u.data.qpos - u.model.opt.timestep * u.data.qvel  # undo the last Euler substep
    mujoco.mj_kinematics(u.model, probe)
    np.testing.assert_allclose(obs[17:20], probe.body("torso").xpos, atol=1e-12)
    np.testing.assert_allclose(obs[17:20], [probe.qpos[0], 0.0, 0.7 + probe.qpos[1]], atol=1e-12)
    assert abs(obs[17] - x1) < 0.05


@pytest.mark.parametrize("direction", [1, -1])
def test_cheetah_dir_reward(direction):
    env = gym.make("tenet/HalfCheetahDir-v0", direction=direction)
    env.reset(seed=0)
    qpos, _ = _cheetah_state(env)
    a = np.array([-0.2, 0.4, 0.9, -0.6, 0.1, 0.3])
    _, r, term, _, info = env.step(a)
    v = (env.unwrapped.data.qpos[0] - qpos[0]) / 0.05
    assert r == pytest.approx(direction * v - 0.05 * float(np.sum(a**2)), abs=1e-12)
    assert not term


def test_cheetah_dir_rejects_other_directions():
    with pytest.raises(TenetError, match=r"\+1 or -1"):
        L.HalfCheetahDirEnv(direction=0)


def test_ant_dir_reward_with_contacts():
    env = gym.make("tenet/AntDir-v0", direction_deg=122.4)
    env.reset(seed=0)
    u = env.unwrapped
    qpos = u.init_qpos.copy()
    qpos[:3] = [0.3, -0.2, 0.3]  # low torso: the legs are pressed into the floor
    qvel = np.zeros(u.model.nv)
    qvel[:2] = [-0.8, 1.1]
    u.set_state(qpos, qvel)
    a = 0.3 * np.sin(np.arange(8.0))  # (some patterns lift every foot off the floor)
    obs, r, term, _, info = env.step(a)
    th = np.deg2rad(122.4)
    v = (u.data.qpos[:2] - qpos[:2]) / 0.05
    contact = 5e-4 * float(np.sum(np.clip(u.data.cfrc_ext, -1.0, 1.0) ** 2))
    assert contact > 0.0  # the contact term is exercised, not silently zero
    expected = v @ [np.cos(th), np.sin(th)] - 0.5 * float(np.sum(a**2)) - contact + 1.0
    assert r == pytest.approx(expected, abs=1e-12)
    assert info["reward_contact"] == pytest.approx(-contact)
    np.testing.assert_allclose(obs, np.concatenate([u.data.qpos[2:], u.data.qvel]))
    assert obs.shape == (27,) and not term


@pytest.mark.parametrize("z,terminated", [(1.5, True), (0.6, False)])
def test_ant_terminates_outside_the_healthy_height(z, terminated):
    env = gym.make("tenet/AntDir-v0")
    env.reset(seed=0)
    u = env.unwrapped
    qpos = u.init_qpos.copy()
    qpos[2] = z
    u.set_state(qpos, np.zeros(u.model.nv))
    _, r, term, _, info = env.step(np.zeros(8))
    assert term is terminated
    assert info["reward_survive"] == 1.0  # paid on the terminal step too, as in Prompt-DT


def test_suite_env_stops_after_termination():
    env = get_suite("ant-dir").make_env("dir-000.0deg", "train", 0)
    env.reset()
    u = env.unwrapped
    qpos = u.init_qpos.copy()
    qpos[2] = 1.5
    u.set_state(qpos, np.zeros(u.model.nv))
    _, _, term, trunc, info = env.step(np.zeros(8))
    assert term and not trunc and info["success"] == 0.0
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(8))


# ---------------------------------------------------------------------------------- suites

def test_suites_splits_and_goals():
    vel = get_suite("cheetah-vel")
    assert (vel.obs_dim, vel.act_dim, vel.max_steps) == (20, 6, 200)
    assert len(vel.task_names) == 40 and len(vel.train_tasks) == 35
    np.testing.assert_allclose([vel.goal(t) for t in vel.test_tasks], [0.225, 0.6, 1.2, 1.8, 2.025])
    assert vel.test_tasks == ["vel-0.225", "vel-0.6", "vel-1.2", "vel-1.8", "vel-2.025"]
    np.testing.assert_allclose([vel.goal(t) for t in vel.task_names], np.linspace(0.075, 3.0, 40))

    d = get_suite("cheetah-dir")
    assert d.task_names == d.train_tasks == d.test_tasks == ["dir+1", "dir-1"]
    assert [d.goal(t) for t in d.task_names] == [1, -1]

    ant = get_suite("ant-dir")
    assert (ant.obs_dim, ant.act_dim, ant.max_steps) == (27, 8, 200)
    assert len(ant.task_names) == 50 and len(ant.train_tasks) == 45
    assert ant.test_tasks == [ant.task_names[k] for k in (6, 17, 23, 30, 41)]
    np.testing.assert_allclose([ant.goal(t) for t in ant.test_tasks], [43.2, 122.4, 165.6, 216.0, 295.2])
    for s in (vel, d, ant):
        assert len(set(s.task_names)) == len(s.task_names)
        assert not set(s.train_tasks) & set(s.test_tasks) or s is d
    with pytest.raises(TenetError, match="unknown task"):
        vel.check_task("vel-9.9")


@pytest.mark.parametrize("name", ["cheetah-vel", "cheetah-dir", "ant-dir"])
def test_descriptions_filled_counted_and_distinct(name):
    s = get_suite(name)
    minimum = {"l0": 10, "l0_test": 5, "l1": 10, "l2": 10}
    seen: dict[str, tuple[str, str]] = {}
    for task in s.task_names:
        for level in LEVELS:
            texts = s.descriptions(task, level)
            assert len(texts) >= minimum[level]
            for t in texts:
                typed = level == "l0" and t == t.lower() and t[-1:].isalpha()  # as a user types one
                assert "{" not in t and "}" not in t and (t.endswith((".", "?")) or typed)
                assert t.lower() not in seen, f"{t!r} in {seen.get(t.lower())} and {(task, level)}"
                seen[t.lower()] = (task, level)
    with pytest.raises(TenetError, match="level"):
        s.descriptions(s.task_names[0], "l3")


def test_descriptions_carry_the_goal():
    vel, ant = get_suite("cheetah-vel"), get_suite("ant-dir")
    assert all("1.2 " in t for t in vel.descriptions("vel-1.2", "l0"))
    assert vel.descriptions("vel-3.0", "l0")[0] == "Move forward with target velocity 3.0 m/s."
    assert all("3.5" in t for t in vel.goal_descriptions(3.5, "l1"))
    texts = " ".join(ant.descriptions("dir-043.2deg", "l0"))
    assert "43.2 degrees" in texts and "north-east" in texts
    cheetah = get_suite("cheetah-dir")
    forward, backward = ("forward", "ahead", "front", "head", "positive x", "nose"), \
        ("backward", "reverse", "rear", "tail", "negative x", "behind", "opposite")
    for task, named, opposite in (("dir+1", forward, backward), ("dir-1", backward, forward)):
        for text in (t.lower() for t in cheetah.descriptions(task, "l0")):
            assert any(w in text for w in named) and not any(w in text for w in opposite), (task, text)


@pytest.mark.parametrize("deg,word", [(0, "east"), (90, "north"), (43.2, "north-east"), (180, "west"),
                                      (295.2, "south-south-east"), (359, "east"), (-90, "south")])
def test_compass_words(deg, word):
    assert L.compass_word(deg) == word


def test_variations_are_reset_seeds():
    s = get_suite("cheetah-vel")
    env = s.make_env("vel-1.2", "train", 3)
    a, _ = env.reset(seed=123)
    b, _ = env.reset(seed=456)  # the variation, not the seed, fixes the start
    np.testing.assert_array_equal(a, b)
    raw = gym.make("tenet/HalfCheetahVel-v0", target_velocity=1.2)
    np.testing.assert_array_equal(a, raw.reset(seed=3)[0])  # train variation v = reset seed v
    env.set_variation(4)
    c, _ = env.reset()
    env.set_variation(3, split="test")
    d, _ = env.reset()
    assert not np.allclose(a, c) and not np.allclose(a, d)
    assert s.n_variations("vel-1.2", "test") == L.N_VARIATIONS
    with pytest.raises(TenetError, match="out of range"):
        env.set_variation(L.N_VARIATIONS)


def test_suite_env_truncates_and_reports_no_success():
    env = get_suite("cheetah-dir").make_env("dir-1", "test", 0)
    env.reset()
    for t in range(200):
        _, r, term, trunc, info = env.step(np.zeros(6))
        assert info["success"] == 0.0 and not term
    assert trunc
    with pytest.raises(RuntimeError):
        env.step(np.zeros(6))


def test_out_of_distribution_goal_env():
    s = get_suite("cheetah-vel")
    env = s.make_goal_env(3.5)
    assert env.goal == 3.5 and env.task == "vel-3.5" and env.split == "test"
    env.reset()
    _, _, _, _, info = env.step(np.zeros(6))
    assert info["target_velocity"] == 3.5
    assert get_suite("ant-dir").make_goal_env(-45.0).goal == pytest.approx(315.0)


def test_number_formatting():
    assert [L.format_velocity(v) for v in (0.075, 0.15, 1.2, 3.0, 3.5, 1.23456)] == \
        ["0.075", "0.15", "1.2", "3.0", "3.5", "1.235"]
    assert [L.format_degrees(d) for d in (0.0, 43.2, 180.0, 352.8)] == ["0", "43.2", "180", "352.8"]
    assert re.fullmatch(r"dir-\d{3}\.\ddeg", get_suite("ant-dir").task_name(359.97))
