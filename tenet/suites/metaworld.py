"""Meta-World v3 suites: MT10, MT50 (goal observed) and ML1 Pick-Place (goal only in the sentence).

Observation (39 floats, float64), verified against metaworld 3.1.1 `SawyerXYZEnv._get_obs`:

    =======  ==========================================================================
    index    meaning
    =======  ==========================================================================
    0:3      end-effector (hand) xyz, metres
    3        gripper opening, 0 (closed) .. 1 (open), finger distance / 0.1 m, clipped
    4:7      object 1 position xyz
    7:11     object 1 orientation quaternion (scipy order x, y, z, w)
    11:18    object 2 position (11:14) and quaternion (14:18); zeros if the task has one object
    18:36    the same 18 entries (0:18) from the previous step (equal to 0:18 after reset)
    36:39    goal position xyz (MT10/MT50); zeros in ML1 Pick-Place (goal hidden)
    =======  ==========================================================================

Action (4 floats in [-1, 1]): hand displacement xyz (x 1 cm per unit), gripper effort (+1 closes).

Goal variations.  Meta-World draws 50 "rand_vecs" (object and goal positions) per task with a
seeded global RNG (`metaworld._make_tasks`).  Building `MT50(seed)` does that for all 50 tasks
(~1 minute), so we call `MT1(env_name, seed)` per task, lazily, and cache the rand_vecs in memory
and under `cache_dir()/metaworld/` (a few KB per task).  Split "train" = the 50 variations of
benchmark seed TRAIN_SEED, split "test" = those of TEST_SEED, and for MT10/MT50 split "val" = those
of VAL_SEED: goals neither training nor the reported test numbers use, on which recipes are chosen;
"val-wide" adds those of two more seeds (VAL_WIDE_SEEDS), for decisions about one task.
ML1 Pick-Place has no "val" (its split seed draws puck positions, below).

ML1 Pick-Place.  Task k ("pick-place-goal-kk") is goal k of `ML1("pick-place-v3", seed=0)`'s train
tasks (identical to `MT1("pick-place-v3", seed=0)`'s rand_vecs; only observability differs).  The
goal is hidden (obs[36:39] = 0).  Within a task the goal stays fixed and `variation` moves the puck:
its start xy is drawn uniformly from the env's object range with
`numpy.random.default_rng([split_seed, k, variation])` (split_seed 0 for train, 1 for test),
redrawn until it is >= 0.15 m from the goal in xy (the env's own constraint; with a frozen
rand_vec a violating draw would make `reset_model` loop forever).

ML1 Pick-Place with N tasks (`ml1-pick-place:N`, the scaling study).  N = 50 is the suite above,
unchanged.  For any other N in [ML1_MIN_TASKS, ML1_MAX_TASKS] task k ("pick-place-goal-kkkk") has
goal k of one seeded stream (`numpy.random.default_rng(ML1_GOAL_SEED)`) of uniform draws from the
env's own `goal_space` (pick-place-v3: x -10..10 cm, y 80..90 cm, z 5..30 cm), rounded to the
millimetre so the sentence (which prints 0.1 cm) names the goal exactly, a repeated goal redrawn.
The stream is one sequence, so the goals of N are the first N goals of any larger N, and task k's
demo shard is the same for every N (`shard_family`: one collection of the largest N serves all).  Every tenth
task (k % 10 == 9) is held out: N // 10 test tasks.  The millimetre grid of the goal box holds
201 x 101 x 251 = 5.1 M goals; ML1_MAX_TASKS = 10000 is a cap on the task list (descriptions,
embeddings and one demo shard per task), not on the geometry (the paper's largest N is 1600).
"""

from __future__ import annotations

import os
import pickle
import tempfile
from functools import lru_cache
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import metaworld
import metaworld.env_dict as env_dict
import numpy as np
from metaworld.types import Task

from tenet.errors import TenetError
from tenet.quantities import QuantitySlot
from tenet.paths import cache_dir
from tenet.suites.base import Suite, load_descriptions

OBS_TABLE = {
    "0:3": "end-effector (hand) xyz, metres",
    "3": "gripper opening, 0 closed .. 1 open",
    "4:7": "object 1 position xyz",
    "7:11": "object 1 quaternion (x, y, z, w)",
    "11:14": "object 2 position xyz (zeros if the task has one object)",
    "14:18": "object 2 quaternion (x, y, z, w)",
    "18:36": "entries 0:18 of the previous step",
    "36:39": "goal position xyz (MT10/MT50; zeros in ML1, where the sentence carries it)",
}
"""Observation index -> meaning, for the generated header's manual (same as the docstring)."""

ACT_TABLE = {
    "0:3": "hand displacement xyz (1 cm per unit)",
    "3": "gripper effort (+1 closes)",
}
"""Action index -> meaning."""

TRAIN_SEED = 0
TEST_SEED = 1
VAL_SEED = 2  # MT10/MT50 only (MTSuite.splits)
VAL_WIDE_SEEDS = (2, 3, 4)
"""split "val-wide": the goals of these benchmark seeds, val's 50 first; enough episodes to judge one
task (a rate near 0.9 over 50 episodes has a standard error of 0.04)."""
N_VARIATIONS = 50  # Meta-World's _N_GOALS
MAX_STEPS = 500  # Meta-World's max_path_length; its step() raises beyond it
OBS_DIM = 39
ACT_DIM = 4
GOAL = slice(36, 39)

ML1_ENV = "pick-place-v3"
ML1_BENCH_SEED = 0
ML1_TEST_INDICES = (11, 17, 25, 36, 41)
ML1_MIN_TASKS = 10  # 10 % held out: at least one test task
ML1_MAX_TASKS = 10000  # see the module docstring: a cap on the task list, not the goal space
ML1_SAMPLED_SHARDS = "ml1-pick-place:sampled"  # the shard family of every ml1-pick-place:N, N != 50
ML1_GOAL_SEED = 2026  # the stream of sampled goals of ml1-pick-place:N (N != 50)
_SPLIT_SEEDS = {"train": (TRAIN_SEED,), "test": (TEST_SEED,), "val": (VAL_SEED,), "val-wide": VAL_WIDE_SEEDS}
"""The benchmark seeds whose goals make up each split, N_VARIATIONS per seed, in this order."""


def _mw_version() -> str:
    return version("metaworld")


def _write_npy_atomic(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, array)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@lru_cache(maxsize=None)
def rand_vecs(env_name: str, seed: int) -> np.ndarray:
    """The 50 goal variations (rand_vecs) Meta-World's MT1(env_name, seed) would use, (50, k)."""
    path = cache_dir() / "metaworld" / f"randvec-{env_name}-s{seed}-mw{_mw_version()}.npy"
    if path.exists():
        try:
            vecs = np.load(path)
            if vecs.ndim == 2 and vecs.shape[0] == N_VARIATIONS:
                return vecs
        except (OSError, ValueError):
            pass  # corrupt cache entry: rebuild below
    vecs = _build_rand_vecs(env_name, seed)
    _write_npy_atomic(path, vecs)
    return vecs


def _build_rand_vecs(env_name: str, seed: int) -> np.ndarray:
    bench = metaworld.MT1(env_name, seed=seed)
    return np.stack([pickle.loads(t.data)["rand_vec"] for t in bench.train_tasks]).astype(np.float64)


def _env_classes() -> dict[str, type]:
    return env_dict.ALL_V3_ENVIRONMENTS


def _make_raw_env(env_name: str, rand_vec: np.ndarray, goal_hidden: bool):
    """A Meta-World env with its rand_vec frozen to one variation, via the official set_task."""
    cls = _env_classes()[env_name]
    raw = cls()
    _set_rand_vec(raw, env_name, rand_vec, goal_hidden)
    return raw


def _set_rand_vec(raw: Any, env_name: str, rand_vec: np.ndarray, goal_hidden: bool) -> None:
    data = dict(rand_vec=np.asarray(rand_vec, dtype=np.float64), env_cls=type(raw),
                partially_observable=goal_hidden)
    raw.set_task(Task(env_name=env_name, data=pickle.dumps(data)))


class MetaWorldTaskEnv(gym.Wrapper):
    """One Meta-World task at one variation, with the observation the policy sees.

    reset(seed) -> (obs float64 (39,), info); step(a) -> (obs, r, terminated, truncated, info) with
    info["success"] in {0.0, 1.0}; truncated after `max_steps` steps (never raises at 500).
    terminated is always False (Meta-World never terminates; evaluation stops at first success).
    `env.unwrapped` is the raw SawyerXYZEnv (experts read `_target_pos` from it).
    """

    def __init__(self, raw: Any, suite: "MetaWorldSuite", task: str, split: str, variation: int,
                 env_name: str, goal_hidden: bool, max_steps: int = MAX_STEPS):
        super().__init__(raw)
        self.suite = suite
        self.task = task
        self.split = split
        self.variation = int(variation)
        self.env_name = env_name
        self.goal_hidden = goal_hidden
        self.max_steps = max_steps
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self._t = 0

    @property
    def goal(self) -> np.ndarray:
        """The true goal xyz of the current episode (valid after reset)."""
        return np.array(self.env.unwrapped._target_pos, dtype=np.float64)

    @property
    def elapsed_steps(self) -> int:
        return self._t

    def set_variation(self, variation: int, split: str | None = None) -> None:
        """Switch to another variation without rebuilding the MuJoCo model (~0.1-0.3 s saved)."""
        split = self.split if split is None else split
        self.suite.check_split(split)
        self.suite.check_variation(self.task, split, variation)
        vec = self.suite.rand_vec(self.task, split, variation)
        _set_rand_vec(self.env.unwrapped, self.env_name, vec, self.goal_hidden)
        self.split, self.variation = split, int(variation)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.unwrapped.seed(int(seed))  # object/goal placement is frozen; this seeds spaces
        obs, info = self.env.reset()
        self._t = 0
        obs = self._policy_obs(obs)
        return obs, dict(info)

    def step(self, action):
        if self._t >= self.max_steps:
            raise RuntimeError(f"episode is over after {self.max_steps} steps: call reset()")
        a = np.asarray(action, dtype=np.float64).reshape(ACT_DIM)
        obs, reward, _terminated, _truncated, info = self.env.step(a)
        self._t += 1
        info = dict(info)
        info["success"] = float(bool(info.get("success", 0.0)))
        return self._policy_obs(obs), float(reward), False, self._t >= self.max_steps, info

    def _policy_obs(self, obs: np.ndarray) -> np.ndarray:
        obs = np.array(obs, dtype=np.float64).reshape(OBS_DIM)
        if self.goal_hidden:
            obs[GOAL] = 0.0
        return obs


class MetaWorldSuite(Suite):
    """Shared plumbing of the Meta-World suites; tasks map to a Meta-World env name."""

    obs_dim = OBS_DIM
    act_dim = ACT_DIM
    max_steps = MAX_STEPS
    # v1 (Dec 2026): repaired peg-insert-side expert, 20 expert steps recorded past the first success
    post_success_steps = 20
    dataset_version = 1
    goal_hidden = False
    resets_repeat = True  # the variation places every object; the scripts are deterministic
    obs_table = OBS_TABLE
    act_table = ACT_TABLE

    def env_name(self, task: str) -> str:
        raise NotImplementedError

    def rand_vec(self, task: str, split: str, variation: int) -> np.ndarray:
        raise NotImplementedError

    def n_variations(self, task: str, split: str) -> int:
        self.check_task(task)
        self.check_split(split)
        return N_VARIATIONS * len(_SPLIT_SEEDS[split])

    def make_env(self, task: str, split: str, variation: int) -> MetaWorldTaskEnv:
        self.check_task(task)
        self.check_split(split)
        self.check_variation(task, split, variation)
        name = self.env_name(task)
        raw = _make_raw_env(name, self.rand_vec(task, split, variation), self.goal_hidden)
        return MetaWorldTaskEnv(raw, self, task, split, variation, name, self.goal_hidden, self.max_steps)


class MTSuite(MetaWorldSuite):
    """MT10 / MT50: tasks are Meta-World env names; the goal is observed (obs[36:39])."""

    # v2 (Dec 2026): repaired reach and stick-pull experts (ML1 has neither task: it stays v1)
    # v3 (Dec 2026): door-open/door-close observations stored as observed (their scripts used to
    # edit the stored array in place); ML1 (pick-place) was never affected
    dataset_version = 3
    splits = ("train", "test", "val", "val-wide")

    def __init__(self, name: str, env_names: list[str]):
        self.name = name
        self.task_names = list(env_names)
        self.train_tasks = list(env_names)  # generalisation is over goal variations, not tasks
        self.test_tasks = list(env_names)

    def env_name(self, task: str) -> str:
        self.check_task(task)
        return task

    def rand_vec(self, task: str, split: str, variation: int) -> np.ndarray:
        self.check_split(split)
        seed, variation = divmod(int(variation), N_VARIATIONS)
        return rand_vecs(self.env_name(task), _SPLIT_SEEDS[split][seed])[variation]

    def descriptions(self, task: str, level: str) -> list[str]:
        self.check_task(task)
        self.check_level(level)
        data = load_descriptions("metaworld.json")
        try:
            texts = data["tasks"][task][level]
        except KeyError:
            raise TenetError(f"metaworld.json has no {level!r} descriptions for {task}") from None
        return list(texts)


class MT10Suite(MTSuite):
    def __init__(self):
        super().__init__("mt10", mt_task_names("mt10"))


class MT50Suite(MTSuite):
    # v4 (Dec 2026): repaired sweep-into and basketball experts (gripper closed too early); MT10 has
    # neither task, so it stays v3 (as ML1 stayed v1 at v2). v5: the soccer expert pushes along the
    # ball-goal line (MT10 again unaffected). v6: the push-back expert holds the cube and drags it
    # slowly enough to keep it (MT10 again unaffected). v7: the disassemble expert descends with open
    # fingers and closes before it lifts
    dataset_version = 7

    def __init__(self):
        super().__init__("mt50", mt_task_names("mt50"))


def _fmt_cm(metres: float) -> str:
    value = round(float(metres) * 100.0, 1) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{value:.1f}"


@lru_cache(maxsize=None)
def ml1_goal_space() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) xyz metres of pick-place-v3's goal_space, read from Meta-World's env."""
    space = _env_classes()[ML1_ENV]().goal_space
    return np.array(space.low, dtype=np.float64), np.array(space.high, dtype=np.float64)


def sampled_goals(n: int) -> np.ndarray:
    """The first n goals (n, 3) metres of ml1-pick-place:N's stream, distinct at 1 mm (docstring)."""
    low, high = (np.round(v * 1000.0).astype(np.int64) for v in ml1_goal_space())  # mm; bounds are on the grid
    rng = np.random.default_rng(ML1_GOAL_SEED)
    goals: list[tuple[int, int, int]] = []
    seen: set[tuple[int, int, int]] = set()
    while len(goals) < n:
        mm = tuple(int(v) for v in np.round(rng.uniform(low / 1000.0, high / 1000.0) * 1000.0))
        if mm not in seen:  # a repeated goal would be two tasks with the same sentences
            seen.add(mm)
            goals.append(mm)
    return np.array(goals, dtype=np.float64) / 1000.0


def check_ml1_task_count(n: int) -> None:
    if not ML1_MIN_TASKS <= n <= ML1_MAX_TASKS:
        raise TenetError(f"ml1-pick-place:{n}: the task count must be {ML1_MIN_TASKS}..{ML1_MAX_TASKS} "
                         f"(10 % held out; {ML1_MAX_TASKS} caps the task list)")


class ML1PickPlaceSuite(MetaWorldSuite):
    """ML1 Pick-Place: 50 goals, 5 held out; the goal is hidden and carried by the sentence.

    n_tasks != 50: `ml1-pick-place:N`, N goals sampled from the goal space, every tenth held out."""

    goal_hidden = True
    takes_task_count = True  # the registry accepts "ml1-pick-place:N"
    quantity_slots = (QuantitySlot("x", "length", "cm", "x"), QuantitySlot("y", "length", "cm", "y"),
                      QuantitySlot("z", "length", "cm", "z"))

    def __init__(self, n_tasks: int = N_VARIATIONS):
        n_tasks = int(n_tasks)
        self._obj_space: tuple[np.ndarray, np.ndarray] | None = None
        self._goals: np.ndarray | None = None  # (N, 3) sampled goals; None: Meta-World's 50
        if n_tasks == N_VARIATIONS:
            self.name = "ml1-pick-place"
            self.task_names = [f"pick-place-goal-{k:02d}" for k in range(N_VARIATIONS)]
            self.test_tasks = [self.task_names[k] for k in ML1_TEST_INDICES]
        else:
            check_ml1_task_count(n_tasks)
            self.name = f"ml1-pick-place:{n_tasks}"
            width = len(str(ML1_MAX_TASKS - 1))
            self.task_names = [f"pick-place-goal-{k:0{width}d}" for k in range(n_tasks)]
            self.test_tasks = [t for k, t in enumerate(self.task_names) if k % 10 == 9]
            self._goals = sampled_goals(n_tasks)
        self.train_tasks = [t for t in self.task_names if t not in set(self.test_tasks)]
        self._index = {t: k for k, t in enumerate(self.task_names)}

    @property
    def shard_family(self) -> str:
        """Task k of every sampled N has goal k of one stream and the same per-task seeds, so its
        shard is the same bytes for any N: the scaling study collects its largest N once."""
        return self.name if self._goals is None else ML1_SAMPLED_SHARDS

    def task_index(self, name: str) -> int:
        """As Suite's, by dict: descriptions of 10000 tasks would otherwise cost 10000 list scans."""
        self.check_task(name)
        return self._index[name]

    def env_name(self, task: str) -> str:
        self.check_task(task)
        return ML1_ENV

    def goal(self, task: str) -> np.ndarray:
        """The fixed goal xyz (metres) of a task."""
        if self._goals is not None:
            return self._goals[self.task_index(task)].copy()
        return rand_vecs(ML1_ENV, ML1_BENCH_SEED)[self.task_index(task)][3:6].copy()

    def _object_range(self) -> tuple[np.ndarray, np.ndarray]:
        if self._obj_space is None:
            space = _env_classes()[ML1_ENV]()._random_reset_space
            self._obj_space = (np.array(space.low[:3]), np.array(space.high[:3]))
        return self._obj_space

    def rand_vec(self, task: str, split: str, variation: int) -> np.ndarray:
        self.check_split(split)
        k = self.task_index(task)
        goal = self.goal(task)
        low, high = self._object_range()
        (seed,) = _SPLIT_SEEDS[split]  # ML1 has no multi-seed split
        rng = np.random.default_rng([seed, k, int(variation)])
        while True:
            obj = rng.uniform(low, high)
            if np.linalg.norm(obj[:2] - goal[:2]) >= 0.15:
                return np.concatenate([obj, goal])

    def descriptions(self, task: str, level: str) -> list[str]:
        self.check_task(task)
        self.check_level(level)
        data = load_descriptions("ml1-pick-place.json")
        try:
            templates = data[level]
        except KeyError:
            raise TenetError(f"ml1-pick-place.json has no {level!r} templates") from None
        x, y, z = (_fmt_cm(v) for v in self.goal(task))
        try:
            return [t.format(x=x, y=y, z=z) for t in templates]
        except (KeyError, IndexError, ValueError) as exc:
            raise TenetError(f"ml1-pick-place.json: bad template in {level!r}: {exc}") from None


def mt_task_names(which: str) -> list[str]:
    return list({"mt10": env_dict.MT10_V3, "mt50": env_dict.MT50_V3}[which].keys())
