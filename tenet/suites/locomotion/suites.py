"""MuJoCo locomotion suites (Prompt-DT definitions): Cheetah-Vel, Cheetah-Dir and Ant-Dir.

The sentence carries a number (a target velocity) or a direction, and the policy must follow it on
targets it never saw.  Rewards, observations, horizon and task sets follow Prompt-DT's env code
(mxu34/prompt-dt, `envs/mujoco-control-envs/mujoco_control_envs/tp_envs/`, itself from PEARL), on
Gymnasium's bundled MuJoCo models (`half_cheetah.xml`, `ant.xml`, the models of HalfCheetah-v5 and
Ant-v5; dt = 0.01 s x frame_skip 5 = 0.05 s, as in Prompt-DT).

Gymnasium ids (registered on `import tenet`, `tenet/suites/locomotion/__init__.py`; the entry
points are "module:Class" strings, so `gymnasium.make("tenet:tenet/AntDir-v0")` needs no import):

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
Prompt-DT's (qpos + U(-0.1, 0.1), qvel + 0.1 N(0, 1)).  The same starts serve every task.  There
is no "val" split (`Suite.splits`): a held-out goal is a test task, and no third set is defined.

Episodes last 200 steps (truncated); Ant-Dir also terminates when the torso height leaves
[0.2, 1.0].  There is no success signal: the suite envs report info["success"] = 0.0 always, and
the metric is the return (and for Cheetah-Vel the achieved velocity, mean over the last 20 steps).
"""

from __future__ import annotations

import math
import re
from typing import Any

import gymnasium as gym
import numpy as np

from tenet.errors import TenetError
from tenet.quantities import QuantitySlot
from tenet.suites.base import Suite, load_descriptions
from tenet.suites.metrics import summarize_returns
from tenet.suites.locomotion.envs import (
    ANT_ACT_DIM, ANT_DIRECTIONS_DEG, ANT_OBS_DIM, ANT_TEST_INDICES, CHEETAH_ACT_DIM, CHEETAH_OBS_DIM,
    DIRECTIONS, MAX_STEPS, N_VARIATIONS, VEL_TARGETS, VEL_TEST_INDICES, AntDirEnv, HalfCheetahDirEnv,
    TEST_SEED_OFFSET, HalfCheetahVelEnv, _LocomotionEnv, normalize_degrees,
)

_SPLIT_OFFSET = {"train": 0, "test": TEST_SEED_OFFSET}

_SPEED = re.compile(r"(\d+(?:\.\d+)?|\.\d+)\s*(?:m/s|m s\^?-1|met(?:er|re)s?\s+(?:per|a|each)\s+second)",
                    re.IGNORECASE)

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


def compass_word(deg: float) -> str:
    """Nearest of the 16 compass points (0 deg = east, counterclockwise; 90 deg = north)."""
    return COMPASS_16[int(math.floor(normalize_degrees(deg) / 22.5 + 0.5)) % 16]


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
    ppo_frame = "goal-input"
    """How the goal reaches a PPO expert's actor (tenet/experts/ppo.py): "heading" (Ant-Dir) or
    "goal-input" (the goal value appended to the observation)."""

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

    def sample_training_goal(self, rng: np.random.Generator) -> float:
        """A goal for one PPO training episode: uniform over the span of the task set's goals, so
        the expert also serves the goals between the tasks."""
        goals = list(self._goals.values())
        return float(rng.uniform(min(goals), max(goals)))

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


class CheetahVelSuite(LocomotionSuite):
    obs_dim = CHEETAH_OBS_DIM
    act_dim = CHEETAH_ACT_DIM
    env_class = HalfCheetahVelEnv
    descriptions_file = "cheetah-vel.json"

    def __init__(self):
        names = [self.task_name(v) for v in VEL_TARGETS]
        super().__init__("cheetah-vel", list(VEL_TARGETS), names, VEL_TEST_INDICES)

    goal_quantity = "velocity"
    quantity_slots = (QuantitySlot("velocity", "speed", "m/s"),)
    velocity_key = "x_velocity"  # the env's info entry holding the step's forward velocity

    def rollout_options(self) -> dict[str, Any]:
        return {"velocity_key": self.velocity_key}

    def instructed(self, task: str, sentence: str | None = None) -> float | None:
        """The task's target speed; a free-form sentence is scored against the speed it names."""
        named = None if sentence is None else self.instructed_velocity(sentence)
        return self.goal(task) if named is None else named

    def summarize(self, episodes: list[dict], task: str, instructed: float | None = None) -> dict:
        return summarize_returns(episodes, instructed=instructed)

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
    quantity_slots = (QuantitySlot("direction", "direction", "sign"),)  # +1 forward, -1 backward, from the words

    def __init__(self):
        names = [self.task_name(d) for d in DIRECTIONS]
        super().__init__("cheetah-dir", list(DIRECTIONS), names, ())
        self.test_tasks = list(names)  # Prompt-DT: train = test

    def sample_training_goal(self, rng: np.random.Generator) -> float:
        """Forward or backward, equally often: there is no goal between the two."""
        return float(DIRECTIONS[int(rng.integers(len(DIRECTIONS)))])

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
    ppo_frame = "heading"
    goal_quantity = "heading"
    quantity_slots = (QuantitySlot("heading", "angle", "deg"),)

    def rollout_options(self) -> dict[str, Any]:
        return {"track_heading": True}

    def summarize(self, episodes: list[dict], task: str, instructed: float | None = None) -> dict:
        return summarize_returns(episodes, heading=self.goal(task))

    def __init__(self):
        names = [self.task_name(d) for d in ANT_DIRECTIONS_DEG]
        super().__init__("ant-dir", list(ANT_DIRECTIONS_DEG), names, ANT_TEST_INDICES)

    def task_name(self, goal: float) -> str:
        return f"dir-{round(normalize_degrees(goal), 1) % 360.0:05.1f}deg"

    def placeholders(self, goal: float) -> dict[str, str]:
        return {"deg": format_degrees(normalize_degrees(goal)), "compass": compass_word(goal)}
