"""Ant-Dir's yaw symmetry: observations rotated about the vertical, and the check for it.

Why: the ant on a flat floor has the same dynamics and the same reward after a rotation about the
vertical.  Rotating a state by psi (torso quaternion, world-frame linear velocity; height, joints
and the body-frame angular velocity are unchanged) and keeping the action gives a state-action pair
that is as good for heading theta + psi as the original was for theta: the simulated states agree
to 1e-12 over 20 steps and so do the forward, control and survive rewards; only the tiny contact
cost, which clips world-frame force components, shifts (by ~5e-4 per step; tests/test_symmetry.py).
The training recipe that uses it is tenet/recipes/rotation.py; the PPO expert (experts/ppo.py)
serves every heading with one heading-frame policy through it.  Measured effects: docs/results.
"""

from __future__ import annotations

import numpy as np

from tenet.errors import TenetError
from tenet.suites.locomotion.envs import ANT_OBS_LINEAR_VELOCITY_XY, ANT_OBS_QUAT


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
