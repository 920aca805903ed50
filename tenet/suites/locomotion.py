"""MuJoCo locomotion suites (Prompt-DT definitions): Cheetah-Vel, Cheetah-Dir and Ant-Dir.

The sentence carries a number (a target velocity) or a direction, and the policy must follow it on
targets it never saw.  Rewards, observations, horizon and task sets follow Prompt-DT's env code
(mxu34/prompt-dt, `envs/mujoco-control-envs/mujoco_control_envs/tp_envs/`, itself from PEARL), on
Gymnasium's bundled MuJoCo models (`half_cheetah.xml`, `ant.xml`, the models of HalfCheetah-v5 and
Ant-v5; dt = 0.01 s x frame_skip 5 = 0.05 s, as in Prompt-DT).

Gymnasium ids (registered when this module is imported; the entry points are "module:Class"
strings, so `gymnasium.make("tenet.suites.locomotion:tenet/AntDir-v0")` works without an import):

    gymnasium.make("tenet/HalfCheetahVel-v0", target_velocity=1.2)
    gymnasium.make("tenet/HalfCheetahDir-v0", direction=-1)
    gymnasium.make("tenet/AntDir-v0", direction_deg=43.2)

Suites (`get_suite("cheetah-vel" | "cheetah-dir" | "ant-dir")`):

    =============  ====================================  ===========================================
    suite          tasks (index: name)                   test tasks (DESIGN.md 3.4)
    =============  ====================================  ===========================================
    cheetah-vel    40 targets linspace(0.075, 3.0, 40)   indices 2, 7, 15, 23, 26
                   "vel-0.075", "vel-0.15", .., "vel-3.0"  (0.225, 0.6, 1.2, 1.8, 2.025 m/s)
    cheetah-dir    0: "dir+1" (forward), 1: "dir-1"       train = test (Prompt-DT's cheetah_dir_2)
                   (Prompt-DT's gen_env order)
    ant-dir        50 directions, k * 7.2 degrees        indices 6, 17, 23, 30, 41
                   "dir-000.0deg", .., "dir-352.8deg"      (43.2, 122.4, 165.6, 216.0, 295.2 deg)
    =============  ====================================  ===========================================

Ant-Dir directions.  Prompt-DT samples its 50 directions with `np.random.uniform(0, 2*pi)` and ships
them only as pickles (config/ant_dir/config_ant_dir_task*.pkl, not readable here), so we space them
evenly over [0, 360) degrees instead (same train/test indices).  Angles are counterclockwise from
the world +x axis, which the descriptions call east (+y is north).

Variations.  A variation is an initial-state noise seed: variation v of split "train" resets with
seed v, of split "test" with seed 10_000 + v (N_VARIATIONS = 50 per split), so
`gymnasium.make(...).reset(seed=v)` reproduces the start of train variation v.  The reset noise is
Prompt-DT's (qpos + U(-0.1, 0.1), qvel + 0.1 N(0, 1)).  The same starts serve every task.

Episodes last 200 steps (truncated); Ant-Dir also terminates when the torso height leaves
[0.2, 1.0].  There is no success signal: the suite envs report info["success"] = 0.0 always, and
the metric is the return (and for Cheetah-Vel the achieved velocity, mean over the last 20 steps).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.utils import EzPickle

from tenet.errors import TenetError
from tenet.suites.base import Suite, load_descriptions

MAX_STEPS = 200  # Prompt-DT's max_ep_len for all three
FRAME_SKIP = 5
RESET_NOISE = 0.1
N_VARIATIONS = 50
TEST_SEED_OFFSET = 10_000
_SPLIT_OFFSET = {"train": 0, "test": TEST_SEED_OFFSET}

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

_SPEED = re.compile(r"(\d+(?:\.\d+)?|\.\d+)\s*(?:m/s|m s\^?-1|met(?:er|re)s?\s+(?:per|a|each)\s+second)",
                    re.IGNORECASE)

_ASSETS = Path(gym.__file__).resolve().parent / "envs" / "mujoco" / "assets"

COMPASS_16 = (
    "east", "east-north-east", "north-east", "north-north-east",
    "north", "north-north-west", "north-west", "west-north-west",
    "west", "west-south-west", "south-west", "south-south-west",
    "south", "south-south-east", "south-east", "east-south-east",
)


# -- number formatting shared by task names and descriptions -------------------------------------

def format_velocity(v: float) -> str:
    """0.075 -> "0.075", 0.15 -> "0.15", 3.0 -> "3.0" (rounded to 3 decimals, >= 1 decimal)."""
    text = f"{round(float(v), 3) + 0.0:.3f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def format_degrees(deg: float) -> str:
    """43.2 -> "43.2", 180.0 -> "180" (rounded to 0.1 degree)."""
    value = round(float(deg), 1) + 0.0
    return f"{value:.0f}" if value == int(value) else f"{value:.1f}"


def normalize_degrees(deg: float) -> float:
    value = float(deg) % 360.0
    return 0.0 if math.isclose(value, 360.0) else value


def compass_word(deg: float) -> str:
    """Nearest of the 16 compass points (0 deg = east, counterclockwise; 90 deg = north)."""
    return COMPASS_16[int(math.floor(normalize_degrees(deg) / 22.5 + 0.5)) % 16]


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

ENV_IDS = {
    "tenet/HalfCheetahVel-v0": "tenet.suites.locomotion:HalfCheetahVelEnv",
    "tenet/HalfCheetahDir-v0": "tenet.suites.locomotion:HalfCheetahDirEnv",
    "tenet/AntDir-v0": "tenet.suites.locomotion:AntDirEnv",
}


def register_envs() -> None:
    """Register the three ids with Gymnasium (idempotent)."""
    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=MAX_STEPS)


register_envs()


# -- the suite env wrapper -------------------------------------------------------------------------

class LocomotionTaskEnv(gym.Wrapper):
    """One locomotion task (a goal) at one variation (a reset seed), with the suite's conventions.

    reset(seed) -> (obs float64 (obs_dim,), info): the start state is the variation's, whatever
    `seed` is (it seeds nothing else: the env has no other randomness).
    step(a) -> (obs, r, terminated, truncated, info): truncated after 200 steps; Ant-Dir may
    terminate earlier; stepping a finished episode raises.  info["success"] is always 0.0
    (locomotion has returns, not success) so success-based code runs but learns nothing from it.
    """

    def __init__(self, raw: _LocomotionEnv, suite: "LocomotionSuite", task: str, split: str,
                 variation: int, max_steps: int = MAX_STEPS):
        super().__init__(raw)
        self.suite = suite
        self.task = task
        self.split = split
        self.variation = int(variation)
        self.max_steps = max_steps
        self._t = 0
        self._done = True

    @property
    def goal(self) -> float:
        return self.env.unwrapped.goal

    @property
    def elapsed_steps(self) -> int:
        return self._t

    def reset_seed(self) -> int:
        return variation_seed(self.split, self.variation)

    def set_variation(self, variation: int, split: str | None = None) -> None:
        """Switch to another start state (cheap: only the reset seed changes)."""
        split = self.split if split is None else split
        self.suite.check_split(split)
        if not 0 <= int(variation) < N_VARIATIONS:
            raise TenetError(f"variation {variation} out of range for {self.task} ({split}: 0..{N_VARIATIONS - 1})")
        self.split, self.variation = split, int(variation)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=self.reset_seed())
        self._t = 0
        self._done = False
        info = dict(info)
        info["success"] = 0.0
        return np.asarray(obs, np.float64), info

    def step(self, action):
        if self._done:
            raise RuntimeError("episode is over (terminated or 200 steps): call reset()")
        obs, reward, terminated, _, info = self.env.step(action)
        self._t += 1
        truncated = self._t >= self.max_steps and not terminated
        self._done = bool(terminated or truncated)
        info = dict(info)
        info["success"] = 0.0
        return np.asarray(obs, np.float64), float(reward), bool(terminated), truncated, info


def variation_seed(split: str, variation: int) -> int:
    """The reset seed of a variation: v for train, 10_000 + v for test."""
    return _SPLIT_OFFSET[split] + int(variation)


# -- the suites ------------------------------------------------------------------------------------

class LocomotionSuite(Suite):
    """Shared plumbing: a task is a goal value; envs, descriptions and experts follow from it."""

    max_steps = MAX_STEPS
    env_class: type[_LocomotionEnv]
    descriptions_file: str
    metric = "return"  # no success signal: datasets keep every episode, evaluation reports returns
    expert_name = "mppi"
    default_episodes = 20  # DESIGN.md 4: cloning MPPI data needs 20-30 trajectories per task ...
    default_dart = 0.2  # ... and DART noise on the executed actions (labels stay clean)

    def __init__(self, name: str, goals: list[float], task_names: list[str], test_indices: tuple[int, ...]):
        self.name = name
        self._goals = dict(zip(task_names, goals))
        self.task_names = list(task_names)
        self.test_tasks = [task_names[i] for i in test_indices]
        test = set(self.test_tasks)
        self.train_tasks = [t for t in task_names if t not in test]

    def goal(self, task: str) -> float:
        """The task's goal: velocity (m/s), direction (+1/-1) or heading (degrees)."""
        self.check_task(task)
        return self._goals[task]

    def task_name(self, goal: float) -> str:
        raise NotImplementedError

    def n_variations(self, task: str, split: str) -> int:
        self.check_task(task)
        self.check_split(split)
        return N_VARIATIONS

    def make_env(self, task: str, split: str, variation: int) -> LocomotionTaskEnv:
        self.check_task(task)
        self.check_split(split)
        self.check_variation(task, split, variation)
        return self._wrap(self.goal(task), task, split, variation)

    def make_goal_env(self, goal: float, split: str = "test", variation: int = 0) -> LocomotionTaskEnv:
        """An env for any goal, in the task set or not (e.g. the out-of-distribution 3.5 m/s)."""
        self.check_split(split)
        if not 0 <= int(variation) < N_VARIATIONS:
            raise TenetError(f"variation {variation} out of range (0..{N_VARIATIONS - 1})")
        return self._wrap(goal, self.task_name(goal), split, variation)

    def _wrap(self, goal: float, task: str, split: str, variation: int) -> LocomotionTaskEnv:
        raw = self.env_class(goal)
        return LocomotionTaskEnv(raw, self, task, split, variation, self.max_steps)

    def descriptions(self, task: str, level: str) -> list[str]:
        self.check_task(task)
        return self.goal_descriptions(self.goal(task), level)

    def goal_descriptions(self, goal: float, level: str) -> list[str]:
        """Descriptions for any goal (templates filled with `placeholders(goal)`)."""
        self.check_level(level)
        data = load_descriptions(self.descriptions_file)
        try:
            templates = data[level]
        except KeyError:
            raise TenetError(f"{self.descriptions_file} has no {level!r} templates") from None
        values = self.placeholders(goal)
        try:
            return [t.format(**values) for t in templates]
        except (KeyError, IndexError, ValueError) as exc:
            raise TenetError(f"{self.descriptions_file}: bad template in {level!r}: {exc}") from None

    def placeholders(self, goal: float) -> dict[str, str]:
        raise NotImplementedError

    def _ppo_policy(self, expert: str):
        """None for MPPI ("" or "mppi"); else the PPO expert file's policy ("ppo" = the shipped
        one), which only yaw-symmetric suites take."""
        if expert in ("", self.expert_name):
            return None
        if not self.yaw_symmetric:
            raise TenetError(f"suite {self.name} has only the {self.expert_name} expert (the PPO expert "
                             f"serves heading tasks: ant-dir; got --expert {expert!r})")
        from tenet.experts.ppo import load_expert, resolve_ppo_expert

        return load_expert(resolve_ppo_expert(self.name, expert))

    def expert_tag(self, expert: str) -> str:
        """"" for MPPI; for "ppo" or a PPO expert file (yaw-symmetric suites only) "ppo" + the
        first 10 hex digits of the file's sha256, so a retrained expert never reuses cached data."""
        policy = self._ppo_policy(expert)
        return "" if policy is None else "ppo" + policy.sha256[:10]

    def expert(self, task: str, prior=None, prior_iterations: int = 1, expert: str = ""):
        """The suite's MPPI expert; `prior` (obs -> action) makes it policy-guided (experts/mppi.py),
        with `prior_iterations` planner iterations per step.  `expert` "ppo" (or a PPO expert file):
        the heading-frame PPO expert instead (yaw-symmetric suites, experts/ppo.py)."""
        from tenet.experts.mppi import MPPIExpert

        self.check_task(task)
        policy = self._ppo_policy(expert)
        if policy is not None:
            from tenet.experts.ppo import PPOExpert

            if prior is not None:
                raise TenetError(f"policy-guided collection steers the MPPI expert, not {expert!r}")
            return PPOExpert(policy, self.goal(task))
        if prior is None:
            return MPPIExpert.for_suite(self.name)
        return MPPIExpert.for_suite(self.name, prior=prior, prior_iterations=prior_iterations)


class CheetahVelSuite(LocomotionSuite):
    obs_dim = CHEETAH_OBS_DIM
    act_dim = CHEETAH_ACT_DIM
    env_class = HalfCheetahVelEnv
    descriptions_file = "cheetah-vel.json"

    def __init__(self):
        names = [self.task_name(v) for v in VEL_TARGETS]
        super().__init__("cheetah-vel", list(VEL_TARGETS), names, VEL_TEST_INDICES)

    tracks_velocity = True
    velocity_key = "x_velocity"  # the env's info entry holding the step's forward velocity

    def task_name(self, goal: float) -> str:
        return f"vel-{format_velocity(goal)}"

    def instructed_velocity(self, sentence: str) -> float | None:
        """The one speed a sentence names ("... 3.5 m/s", "2 metres per second"), else None.

        Used to score a free-form instruction against what it asked for rather than against the
        env's target (they differ for an out-of-distribution instruction on an in-range task).
        """
        found = {float(m) for m in _SPEED.findall(sentence)}
        return found.pop() if len(found) == 1 else None

    def placeholders(self, goal: float) -> dict[str, str]:
        return {"v": format_velocity(goal)}


class CheetahDirSuite(LocomotionSuite):
    obs_dim = CHEETAH_OBS_DIM
    act_dim = CHEETAH_ACT_DIM
    env_class = HalfCheetahDirEnv
    descriptions_file = "cheetah-dir.json"

    def __init__(self):
        names = [self.task_name(d) for d in DIRECTIONS]
        super().__init__("cheetah-dir", list(DIRECTIONS), names, ())
        self.test_tasks = list(names)  # Prompt-DT: train = test

    def task_name(self, goal: float) -> str:
        if goal not in (1, -1):
            raise TenetError(f"cheetah direction must be +1 or -1 (got {goal!r})")
        return "dir+1" if goal == 1 else "dir-1"

    def goal_descriptions(self, goal: float, level: str) -> list[str]:
        self.check_level(level)
        task = self.task_name(goal)
        data = load_descriptions(self.descriptions_file)
        try:
            return list(data["tasks"][task][level])
        except KeyError:
            raise TenetError(f"{self.descriptions_file} has no {level!r} descriptions for {task}") from None


class AntDirSuite(LocomotionSuite):
    obs_dim = ANT_OBS_DIM
    act_dim = ANT_ACT_DIM
    env_class = AntDirEnv
    descriptions_file = "ant-dir.json"
    yaw_symmetric = True

    def __init__(self):
        names = [self.task_name(d) for d in ANT_DIRECTIONS_DEG]
        super().__init__("ant-dir", list(ANT_DIRECTIONS_DEG), names, ANT_TEST_INDICES)

    def task_name(self, goal: float) -> str:
        return f"dir-{round(normalize_degrees(goal), 1) % 360.0:05.1f}deg"

    def placeholders(self, goal: float) -> dict[str, str]:
        return {"deg": format_degrees(normalize_degrees(goal)), "compass": compass_word(goal)}


def make_suite(name: str) -> LocomotionSuite:
    """The suite called `name` (one of LOCOMOTION_SUITES)."""
    cls = {"cheetah-vel": CheetahVelSuite, "cheetah-dir": CheetahDirSuite, "ant-dir": AntDirSuite}.get(name)
    if cls is None:
        raise TenetError(f"unknown locomotion suite {name!r}")
    return cls()


LOCOMOTION_SUITES = ("cheetah-vel", "cheetah-dir", "ant-dir")
