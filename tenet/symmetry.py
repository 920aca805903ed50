"""Yaw-rotation data augmentation for Ant-Dir: every episode teaches every training heading.

Why: the ant on a flat floor has the same dynamics and the same reward after a rotation about the
vertical.  Rotating a state by psi (torso quaternion, world-frame linear velocity; height, joints
and the body-frame angular velocity are unchanged) and keeping the action gives a state-action pair
that is as good for heading theta + psi as the original was for theta: the simulated states agree
to 1e-12 over 20 steps and so do the forward, control and survive rewards; only the tiny contact
cost, which clips world-frame force components, shifts (by ~5e-4 per step; tests/test_symmetry.py).
So E episodes per heading over K headings become E * K per heading, without an extra planner call.
Measured (Dec 2026, README): plain cloning of 5 MPPI episodes per direction 142 held out with it,
51 without; through policy-guided rounds it gained nothing (its refits still fail on new episodes).
Cloning the heading-frame PPO expert (experts/ppo.py, whose own symmetry is exact): 441.7 with it
and text noise 0.03, 403.9 without it (held out, 50 rollouts per direction).
"""

from __future__ import annotations

import numpy as np

from tenet.data import Demos
from tenet.errors import TenetError
from tenet.suites.locomotion import ANT_OBS_LINEAR_VELOCITY_XY, ANT_OBS_QUAT


def rotate_ant_observations(obs: np.ndarray, radians: np.ndarray | float) -> np.ndarray:
    """Ant-Dir observations (N, 27) rotated about the world z axis by `radians` (scalar or (N,))."""
    obs = np.asarray(obs)
    psi = np.broadcast_to(np.asarray(radians, np.float64), obs.shape[:1])
    out = obs.astype(np.float64, copy=True)
    c, s = np.cos(psi / 2.0), np.sin(psi / 2.0)
    w, x, y, z = (obs[:, ANT_OBS_QUAT.start + i].astype(np.float64) for i in range(4))
    # q' = (cos psi/2, 0, 0, sin psi/2) * q  (Hamilton product)
    out[:, ANT_OBS_QUAT] = np.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], axis=1)
    vx, vy = (obs[:, ANT_OBS_LINEAR_VELOCITY_XY.start + i].astype(np.float64) for i in range(2))
    out[:, ANT_OBS_LINEAR_VELOCITY_XY] = np.stack([np.cos(psi) * vx - np.sin(psi) * vy,
                                               np.sin(psi) * vx + np.cos(psi) * vy], axis=1)
    return out.astype(obs.dtype, copy=False)


def check_yaw_symmetric(suite) -> None:
    """Refuse suites whose tasks are not headings on a flat floor (before any data is collected)."""
    if not suite.yaw_symmetric:
        raise TenetError(f"--rotate needs a suite whose task is a heading on a flat floor (ant-dir), not {suite.name}")


def augment_by_rotation(demos: Demos, suite, tasks: list[str]) -> Demos:
    """Every state of `tasks` rotated into each task's heading: len(tasks) times the states, each
    labelled with its own expert action.  Episode ids stay those of the source episode."""
    check_yaw_symmetric(suite)
    heading = {demos.task_names.index(t): np.radians(suite.goal(t)) for t in tasks}
    keep = np.isin(demos.task_index, list(heading))
    obs, label, action = demos.obs[keep], demos.label[keep], demos.action[keep]
    source = np.array([heading[int(i)] for i in demos.task_index[keep]])
    episodes = demos.episode_index[keep]
    variation = demos.variation[keep] if len(demos.variation) == len(demos.obs) else np.zeros(0, np.int64)
    parts_obs, parts_task = [], []
    for index, theta in heading.items():
        parts_obs.append(rotate_ant_observations(obs, theta - source))
        parts_task.append(np.full(len(obs), index, np.int64))
    k = len(heading)
    return Demos(
        obs=np.concatenate(parts_obs), label=np.tile(label, (k, 1)), action=np.tile(action, (k, 1)),
        task_index=np.concatenate(parts_task), episode_index=np.tile(episodes, k),
        task_names=list(demos.task_names), success_rate=dict(demos.success_rate),
        dataset_id=demos.dataset_id + "+rotated", variation=np.tile(variation, k),
        mean_return=dict(demos.mean_return),
    )
