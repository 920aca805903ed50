"""MuJoCo locomotion environments (Prompt-DT definitions): Cheetah-Vel, Cheetah-Dir and Ant-Dir.

Rewards, observations and horizon follow Prompt-DT's env code (itself from PEARL), on Gymnasium's
bundled MuJoCo models (`half_cheetah.xml`, `ant.xml`, the models of HalfCheetah-v5 and Ant-v5;
dt = 0.01 s x frame_skip 5 = 0.05 s, as in Prompt-DT).  The suites that wrap them into tasks,
splits and descriptions are in `suites.py`; their Gymnasium ids in `__init__.py`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.utils import EzPickle

from tenet.errors import TenetError

MAX_STEPS = 200  # Prompt-DT's max_ep_len for all three
FRAME_SKIP = 5
RESET_NOISE = 0.1
N_VARIATIONS = 50
TEST_SEED_OFFSET = 10_000

CHEETAH_OBS_DIM = 20
CHEETAH_ACT_DIM = 6
ANT_OBS_DIM = 27
ANT_OBS_QUAT = slice(1, 5)  # qpos[3:7] inside the observation (qpos[2:], qvel): torso (w, x, y, z)
ANT_OBS_LINEAR_VELOCITY_XY = slice(13, 15)  # qvel[0:2], world frame
ANT_ACT_DIM = 8

CTRL_WEIGHT_CHEETAH = 0.05  # Prompt-DT: 0.5 * 1e-1
CTRL_WEIGHT_ANT = 0.5
CONTACT_WEIGHT_ANT = 5e-4  # Prompt-DT: 0.5 * 1e-3, on cfrc_ext clipped to [-1, 1]
SURVIVE_REWARD_ANT = 1.0
ANT_HEALTHY_Z = (0.2, 1.0)

VEL_TARGETS = tuple(float(v) for v in np.linspace(0.075, 3.0, 40))
VEL_TEST_INDICES = (2, 7, 15, 23, 26)
DIRECTIONS = (1, -1)  # Prompt-DT gen_env: cheetah_dir-0 -> +1, cheetah_dir-1 -> -1
ANT_N_DIRECTIONS = 50
ANT_DIRECTIONS_DEG = tuple(360.0 * k / ANT_N_DIRECTIONS for k in range(ANT_N_DIRECTIONS))
ANT_TEST_INDICES = (6, 17, 23, 30, 41)

_ASSETS = Path(gym.__file__).resolve().parent / "envs" / "mujoco" / "assets"

def normalize_degrees(deg: float) -> float:
    """An angle in degrees mapped into [0, 360)."""
    value = float(deg) % 360.0
    return 0.0 if math.isclose(value, 360.0) else value


# -- the environments ------------------------------------------------------------------------------

class _LocomotionEnv(MujocoEnv, EzPickle):
    """Shared plumbing: Gymnasium MuJoCo model, Prompt-DT reset noise, 200-step horizon via make."""

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 20}
    kind: str  # "cheetah" or "ant": tells the MPPI expert how to read and shape the state
    xml: str
    obs_dim: int

    def __init__(self, reset_noise_scale: float = RESET_NOISE, render_mode: str | None = None,
                 **kwargs: Any):
        self._reset_noise_scale = float(reset_noise_scale)
        space = gym.spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float64)
        MujocoEnv.__init__(self, str(_ASSETS / self.xml), FRAME_SKIP, observation_space=space,
                           render_mode=render_mode, default_camera_config={"distance": 4.0}, **kwargs)

    def reset_model(self) -> np.ndarray:
        s = self._reset_noise_scale
        qpos = self.init_qpos + self.np_random.uniform(-s, s, size=self.model.nq)
        qvel = self.init_qvel + s * self.np_random.standard_normal(self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()

    # Vectorised pieces (leading dims free) shared by step() and the MPPI planner.
    def velocity(self, qpos_before: np.ndarray, qpos_after: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def task_reward(self, velocity: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Reward without the (ant-only) contact cost, from `velocity()` and the action."""
        raise NotImplementedError


class _CheetahEnv(_LocomotionEnv):
    """Half-cheetah with Prompt-DT's 20-d observation.

    ## Observation Space
    Box(-inf, inf, (20,), float64): qpos[1:], qvel, then the torso body position
    (`get_body_com("torso")`, which in gym/Gymnasium is the body frame origin `xpos`, not the
    inertial centre `xipos`; for this model it equals (rootx, 0, 0.7 + rootz)).  As in Prompt-DT
    (mujoco-py), `xpos` is read after `mj_step`, so it is computed from the positions one physics
    substep (0.01 s) before qpos: indices 17-19 lag indices 0-1 by one substep.

    | index | meaning                                   | unit    |
    |-------|-------------------------------------------|---------|
    | 0     | rootz: torso height offset (slide z)      | m       |
    | 1     | rooty: torso pitch (hinge y)              | rad     |
    | 2     | bthigh angle                              | rad     |
    | 3     | bshin angle                               | rad     |
    | 4     | bfoot angle                               | rad     |
    | 5     | fthigh angle                              | rad     |
    | 6     | fshin angle                               | rad     |
    | 7     | ffoot angle                               | rad     |
    | 8     | rootx velocity (forward)                  | m/s     |
    | 9     | rootz velocity                            | m/s     |
    | 10    | rooty angular velocity                    | rad/s   |
    | 11-16 | bthigh, bshin, bfoot, fthigh, fshin, ffoot angular velocities | rad/s |
    | 17    | torso x (absolute; grows with distance run) | m     |
    | 18    | torso y (always 0: planar model)          | m       |
    | 19    | torso z (0.7 + index 0)                   | m       |

    ## Action Space
    Box(-1, 1, (6,), float32): torques (gear 120, 90, 60, 120, 60, 30) on bthigh, bshin, bfoot,
    fthigh, fshin, ffoot.  Not clipped by the env (MuJoCo clamps ctrl; the cost uses the raw action).

    ## Starting State
    qpos = 0 + U(-0.1, 0.1), qvel = 0 + 0.1 N(0, 1) per coordinate, drawn from the reset seed.

    ## Episode End
    Never terminates; truncated after 200 steps (`gymnasium.make` adds the TimeLimit).
    """

    kind = "cheetah"
    xml = "half_cheetah.xml"
    obs_dim = CHEETAH_OBS_DIM

    def _get_obs(self) -> np.ndarray:
        return self.observation(self.data)

    def observation(self, data) -> np.ndarray:
        """The observation of any MjData of this model (the planner rolls policies out in its own)."""
        return np.concatenate([data.qpos[1:], data.qvel, data.body("torso").xpos]).astype(np.float64)

    def velocity(self, qpos_before: np.ndarray, qpos_after: np.ndarray) -> np.ndarray:
        return (qpos_after[..., 0] - qpos_before[..., 0]) / self.dt

    def _forward_reward(self, velocity: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def task_reward(self, velocity: np.ndarray, action: np.ndarray) -> np.ndarray:
        ctrl = CTRL_WEIGHT_CHEETAH * np.sum(np.square(action), axis=-1)
        return self._forward_reward(velocity) - ctrl

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(CHEETAH_ACT_DIM)
        q0 = self.data.qpos.copy()
        self.do_simulation(a, self.frame_skip)
        v = float(self.velocity(q0, self.data.qpos))
        forward = float(self._forward_reward(np.asarray(v)))
        ctrl = CTRL_WEIGHT_CHEETAH * float(np.sum(a * a))
        info = {"x_position": float(self.data.qpos[0]), "x_velocity": v,
                "reward_forward": forward, "reward_ctrl": -ctrl}
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), forward - ctrl, False, False, info


class HalfCheetahVelEnv(_CheetahEnv):
    """Half-cheetah running at a target forward velocity (Prompt-DT / PEARL Cheetah-Vel).

    ## Description
    The planar half-cheetah (Gymnasium HalfCheetah-v5 model) must run forward at
    `target_velocity` m/s.  Prompt-DT's tasks use 40 targets `linspace(0.075, 3.0, 40)`.

    ## Rewards
    r = -|v - v*| - 0.05 ||a||^2, v = (x_after - x_before) / dt (rootx, dt = 0.05 s).
    info: reward_forward (-|v - v*|), reward_ctrl (-0.05 ||a||^2), x_velocity, x_position,
    target_velocity.

    ## Arguments
    target_velocity (float, m/s, default 1.0); reset_noise_scale (default 0.1); render_mode.
    """

    def __init__(self, target_velocity: float = 1.0, reset_noise_scale: float = RESET_NOISE,
                 render_mode: str | None = None, **kwargs: Any):
        EzPickle.__init__(self, target_velocity, reset_noise_scale, render_mode, **kwargs)
        self.target_velocity = float(target_velocity)
        super().__init__(reset_noise_scale, render_mode, **kwargs)

    @property
    def goal(self) -> float:
        return self.target_velocity

    def set_goal(self, goal: float) -> None:
        self.target_velocity = float(goal)

    def _forward_reward(self, velocity: np.ndarray) -> np.ndarray:
        return -np.abs(velocity - self.target_velocity)

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        info["target_velocity"] = self.target_velocity
        return obs, r, term, trunc, info


class HalfCheetahDirEnv(_CheetahEnv):
    """Half-cheetah running forward (+1) or backward (-1) as fast as it can (Prompt-DT Cheetah-Dir).

    ## Description
    The planar half-cheetah (Gymnasium HalfCheetah-v5 model) is rewarded for velocity along
    `direction` (+1 forward = +x, -1 backward).

    ## Rewards
    r = d * v - 0.05 ||a||^2, v = (x_after - x_before) / dt.
    info: reward_forward (d * v), reward_ctrl, x_velocity, x_position, direction.

    ## Arguments
    direction (int, +1 or -1, default +1); reset_noise_scale (default 0.1); render_mode.
    """

    def __init__(self, direction: int = 1, reset_noise_scale: float = RESET_NOISE,
                 render_mode: str | None = None, **kwargs: Any):
        EzPickle.__init__(self, direction, reset_noise_scale, render_mode, **kwargs)
        self.set_goal(direction)
        super().__init__(reset_noise_scale, render_mode, **kwargs)

    @property
    def goal(self) -> int:
        return self.direction

    def set_goal(self, goal: float) -> None:
        if goal not in (1, -1):
            raise TenetError(f"cheetah direction must be +1 or -1 (got {goal!r})")
        self.direction = int(goal)

    def _forward_reward(self, velocity: np.ndarray) -> np.ndarray:
        return self.direction * np.asarray(velocity)

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        info["direction"] = self.direction
        return obs, r, term, trunc, info


class AntDirEnv(_LocomotionEnv):
    """Ant walking in a commanded planar direction (Prompt-DT / PEARL Ant-Dir).

    ## Description
    The quadruped ant (Gymnasium Ant-v5 model) must move its torso along the unit vector
    (cos theta, sin theta), theta = `direction_deg` degrees counterclockwise from +x ("east").

    ## Action Space
    Box(-1, 1, (8,), float32): hip and ankle torques (gear 150) of the four legs, in the model's
    actuator order (hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3).

    ## Observation Space
    Box(-inf, inf, (27,), float64): qpos[2:] then qvel (no contact forces, no x/y position).

    | index | meaning                                             | unit  |
    |-------|-----------------------------------------------------|-------|
    | 0     | torso z (height)                                    | m     |
    | 1-4   | torso orientation quaternion (w, x, y, z)           |       |
    | 5-12  | joint angles hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3, hip_4, ankle_4 | rad |
    | 13-15 | torso linear velocity x, y, z (world frame)         | m/s   |
    | 16-18 | torso angular velocity (local frame)                | rad/s |
    | 19-26 | joint angular velocities, same order as 5-12        | rad/s |

    ## Rewards
    r = v_xy . (cos theta, sin theta) - 0.5 ||a||^2 - 5e-4 sum(clip(cfrc_ext, -1, 1)^2) + 1, with
    v_xy = (qpos_xy_after - qpos_xy_before) / dt (dt = 0.05 s; Prompt-DT differences the torso
    `xpos`, the same point one substep earlier, a negligible shift); the survive bonus 1 is paid on
    every step, the terminal one included (as in Prompt-DT).  info: reward_forward, reward_ctrl,
    reward_contact, reward_survive, x_velocity, y_velocity, x_position, y_position, z,
    direction_deg.

    ## Starting State
    qpos = (0, 0, 0.75, 1, 0, 0, 0, 0...) + U(-0.1, 0.1), qvel = 0.1 N(0, 1) per coordinate.

    ## Episode End
    Terminates when the state is not finite or the torso z leaves [0.2, 1.0]; truncated after
    200 steps.

    ## Arguments
    direction_deg (float, degrees, default 0 = +x); reset_noise_scale (default 0.1); render_mode.
    """

    kind = "ant"
    xml = "ant.xml"
    obs_dim = ANT_OBS_DIM

    def __init__(self, direction_deg: float = 0.0, reset_noise_scale: float = RESET_NOISE,
                 render_mode: str | None = None, **kwargs: Any):
        EzPickle.__init__(self, direction_deg, reset_noise_scale, render_mode, **kwargs)
        self.set_goal(direction_deg)
        super().__init__(reset_noise_scale, render_mode, **kwargs)

    @property
    def goal(self) -> float:
        return self.direction_deg

    def set_goal(self, goal: float) -> None:
        if not np.isfinite(goal):
            raise TenetError(f"ant direction must be a finite angle in degrees (got {goal!r})")
        self.direction_deg = normalize_degrees(goal)
        rad = math.radians(self.direction_deg)
        self.direction_vec = np.array([math.cos(rad), math.sin(rad)])

    def _get_obs(self) -> np.ndarray:
        return self.observation(self.data)

    def observation(self, data) -> np.ndarray:
        """The observation of any MjData of this model (the planner rolls policies out in its own)."""
        return np.concatenate([data.qpos[2:], data.qvel]).astype(np.float64)

    def velocity(self, qpos_before: np.ndarray, qpos_after: np.ndarray) -> np.ndarray:
        return (qpos_after[..., :2] - qpos_before[..., :2]) / self.dt

    def task_reward(self, velocity: np.ndarray, action: np.ndarray) -> np.ndarray:
        forward = velocity @ self.direction_vec
        return forward - CTRL_WEIGHT_ANT * np.sum(np.square(action), axis=-1) + SURVIVE_REWARD_ANT

    def is_healthy(self) -> bool:
        q = self.data.qpos
        finite = bool(np.isfinite(q).all() and np.isfinite(self.data.qvel).all())
        return finite and ANT_HEALTHY_Z[0] <= q[2] <= ANT_HEALTHY_Z[1]

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(ANT_ACT_DIM)
        q0 = self.data.qpos.copy()
        self.do_simulation(a, self.frame_skip)  # also runs mj_rnePostConstraint: cfrc_ext is fresh
        v = self.velocity(q0, self.data.qpos)
        forward = float(v @ self.direction_vec)
        ctrl = CTRL_WEIGHT_ANT * float(np.sum(a * a))
        contact = CONTACT_WEIGHT_ANT * float(np.sum(np.square(np.clip(self.data.cfrc_ext, -1.0, 1.0))))
        reward = forward - ctrl - contact + SURVIVE_REWARD_ANT
        q = self.data.qpos
        info = {"x_position": float(q[0]), "y_position": float(q[1]), "z": float(q[2]),
                "x_velocity": float(v[0]), "y_velocity": float(v[1]),
                "reward_forward": forward, "reward_ctrl": -ctrl, "reward_contact": -contact,
                "reward_survive": SURVIVE_REWARD_ANT, "direction_deg": self.direction_deg}
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, not self.is_healthy(), False, info


# The observation, action, start and end sections are common to both cheetah tasks.
_CHEETAH_SECTIONS = _CheetahEnv.__doc__.split("\n", 1)[1]
HalfCheetahVelEnv.__doc__ += _CHEETAH_SECTIONS
HalfCheetahDirEnv.__doc__ += _CHEETAH_SECTIONS
