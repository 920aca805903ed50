"""Yaw-rotation augmentation (tenet/symmetry.py): the ant's physics and reward really are invariant
under a rotation about the vertical (but for the tiny contact cost), and the augmented dataset has
each state in every heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tenet.data.store import Demos
from tenet.errors import TenetError
from tenet.suites import get_suite
from tenet.recipes.rotation import augment_by_rotation
from tenet.suites.locomotion.symmetry import rotate_ant_observations


def test_a_rotated_ant_moves_like_the_original_rotated_and_earns_the_same_reward():
    suite = get_suite("ant-dir")
    psi = 1.1
    base = suite.make_goal_env(20.0, "train", 0).unwrapped
    turned = suite.make_goal_env(20.0 + math.degrees(psi), "train", 0).unwrapped
    base.reset(seed=3)
    turned.reset(seed=3)
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, (25, 8)):  # walk off the start state first: contacts, spin, velocity
        base.step(a)
    qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()
    obs = np.concatenate([qpos[2:], qvel])[None]
    rotated = rotate_ant_observations(obs, psi)[0]
    qpos_r, qvel_r = qpos.copy(), qvel.copy()
    qpos_r[:2] = [math.cos(psi) * qpos[0] - math.sin(psi) * qpos[1], math.sin(psi) * qpos[0] + math.cos(psi) * qpos[1]]
    qpos_r[3:7], qvel_r[:2] = rotated[1:5], rotated[13:15]
    turned.set_state(qpos_r, qvel_r)
    for a in rng.uniform(-1, 1, (20, 8)):
        obs_b, _, _, _, info_b = base.step(a)
        obs_t, _, _, _, info_t = turned.step(a)
        assert np.allclose(rotate_ant_observations(obs_b[None], psi)[0], obs_t, atol=1e-8)
        for term in ("reward_forward", "reward_ctrl", "reward_survive"):
            assert info_b[term] == pytest.approx(info_t[term], abs=1e-8)
        # the contact cost clips world-frame force components, the one term a rotation changes (a little)
        assert info_b["reward_contact"] == pytest.approx(info_t["reward_contact"], abs=2e-3)
    assert not np.allclose(obs_b, obs_t, atol=1e-2)  # the rotation did change the observation


def test_rotation_turns_the_velocity_and_composes():
    obs = np.zeros((1, 27))
    obs[0, 1:5] = [1.0, 0.0, 0.0, 0.0]
    obs[0, 13:15] = [2.0, 0.0]
    quarter = rotate_ant_observations(obs, math.pi / 2)[0]
    assert np.allclose(quarter[13:15], [0.0, 2.0])
    assert np.allclose(quarter[1:5], [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    twice = rotate_ant_observations(rotate_ant_observations(obs, 0.3), 0.4)
    assert np.allclose(twice, rotate_ant_observations(obs, 0.7))
    untouched = [0] + list(range(5, 13)) + list(range(15, 27))
    assert np.array_equal(quarter[untouched], obs[0, untouched])


def _demos(suite, tasks: list[str], per_task: int) -> Demos:
    rng = np.random.default_rng(1)
    n = per_task * len(tasks)
    obs = rng.normal(size=(n, 27)).astype(np.float32)
    obs[:, 1:5] /= np.linalg.norm(obs[:, 1:5], axis=1, keepdims=True)
    index = np.repeat([suite.task_names.index(t) for t in tasks], per_task)
    return Demos(obs=obs, label=rng.uniform(-1, 1, (n, 8)).astype(np.float32), action=np.zeros((n, 8), np.float32),
                 task_index=index, episode_index=np.arange(n) // 3, task_names=list(suite.task_names),
                 success_rate={t: 0.0 for t in tasks}, dataset_id="d", variation=np.zeros(n, np.int64))


def test_every_state_appears_in_every_heading_with_its_own_label():
    suite = get_suite("ant-dir")
    tasks = ["dir-000.0deg", "dir-093.6deg", "dir-223.2deg"]
    demos = _demos(suite, tasks, per_task=4)
    aug = augment_by_rotation(demos, suite, tasks)
    assert len(aug) == 3 * len(demos) and aug.dataset_id == "d+rotated"
    for t in tasks:
        rows = aug.task_index == suite.task_names.index(t)
        assert rows.sum() == len(demos)
        assert np.array_equal(aug.label[rows], demos.label)  # same actions, rotated states
    # the 93.6 deg task's own states come back unrotated; the 0 deg task's arrive turned by 93.6 deg
    own = (aug.task_index == suite.task_names.index("dir-093.6deg"))
    assert np.allclose(aug.obs[own][4:8], demos.obs[4:8], atol=1e-6)
    assert np.allclose(aug.obs[own][:4], rotate_ant_observations(demos.obs[:4], math.radians(93.6)), atol=1e-6)
    # speed in the plane is kept
    speed = np.linalg.norm(demos.obs[:, 13:15], axis=1)
    assert np.allclose(np.linalg.norm(aug.obs[:, 13:15], axis=1), np.tile(speed, 3), atol=1e-5)


def test_states_of_tasks_outside_the_fit_are_left_out():
    suite = get_suite("ant-dir")
    demos = _demos(suite, ["dir-000.0deg", "dir-007.2deg"], per_task=2)
    aug = augment_by_rotation(demos, suite, ["dir-007.2deg"])
    assert len(aug) == 2 and set(aug.task_index) == {suite.task_names.index("dir-007.2deg")}


def test_a_suite_without_the_symmetry_is_refused():
    suite = get_suite("cheetah-dir")
    with pytest.raises(TenetError, match="--rotate needs a suite"):
        augment_by_rotation(_demos(get_suite("ant-dir"), ["dir-000.0deg"], 1), suite, ["dir+1"])
