"""What every benchmark suite offers: task list, splits, descriptions, env factory.

A suite is data plus small adapters; training, evaluation and export only talk to this interface,
so adding a benchmark means adding a suite module and a descriptions file.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

from tenet.errors import TenetError
from tenet.quantities import QuantitySlot
from tenet.suites.metrics import summarize_returns, summarize_success

LEVELS = ("l0", "l0_test", "l1", "l2")
"""Description levels: l0 = canonical training sentences, l0_test = held-out canonical phrasings,
l1 / l2 = increasingly free paraphrases (evaluation only)."""

SPLITS = ("train", "test", "val", "val-wide")
"""Every split a suite may define: "train" (the demonstrations), "test" (what results report) and
"val" (unseen goal variations for choosing a recipe without the test data) and "val-wide" (val's
and more, enough to judge one task); the last two only in suites that list them in `Suite.splits`."""


@lru_cache(maxsize=None)
def load_descriptions(filename: str) -> dict:
    """Read a descriptions data file shipped in tenet/suites/descriptions (cached per process)."""
    path = resources.files("tenet.suites").joinpath("descriptions", filename)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TenetError(f"descriptions file tenet/suites/descriptions/{filename} is missing") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TenetError(f"descriptions file {filename} is not valid JSON: {exc}") from None
    if data.get("version") != 1:
        raise TenetError(f"descriptions file {filename}: unsupported version {data.get('version')!r}")
    return data


class Suite:
    """Base class: subclasses fill the task lists and implement the env/expert/description hooks."""

    name: str
    obs_dim: int
    act_dim: int
    max_steps: int
    task_names: list[str]
    train_tasks: list[str]
    test_tasks: list[str]
    splits: tuple[str, ...] = ("train", "test")
    """The splits this suite defines (SPLITS; "val" only where the suite says what it is)."""

    post_success_steps: int = 0
    """expert steps recorded after an episode's first success (0: the episode ends there)"""
    dataset_version: int = 0
    """bumped whenever the experts or the recording change, so cached datasets are not reused"""

    metric: str = "success"
    """What evaluation reports: "success" (Meta-World: info["success"] reached within the horizon;
    datasets keep successful episodes) or "return" (locomotion: no success signal, so datasets keep
    every episode and evaluation reports returns)."""
    goal_quantity: str | None = None
    """The number a task's sentence carries when its goal is one: "velocity" (m/s, Cheetah-Vel) or
    "heading" (degrees, Ant-Dir); evaluation then reports how well it was followed (`summarize`)
    and the text probe reads it off the embedding."""
    quantity_slots: tuple[QuantitySlot, ...] = ()
    """The numbers the suite's sentences carry (tenet/quantities.py), read beside the embedding by
    `tenet-train --quantities on`."""
    yaw_symmetric: bool = False
    """Ant-Dir: each task is a heading on a flat floor, so a state rotated about the vertical is as
    good for the rotated heading (tenet-train --rotate, suites/locomotion/symmetry.py)."""
    ppo_frame: str | None = None
    """How the goal reaches a PPO expert's actor (tenet/experts/ppo.py FRAMES); None: no PPO expert."""
    expert_name: str = "metaworld-scripted"
    """The suite's default expert (tenet/experts: make_expert), recorded as the Minari dataset's
    algorithm name."""
    obs_table: dict[str, str] = {}
    """Observation index -> meaning, for the generated header's manual (empty: no table)."""
    act_table: dict[str, str] = {}
    """Action index -> meaning."""
    default_episodes: int = 40
    """Expert episodes per task when a collection does not say (tenet-collect)."""
    default_dart: float = 0.0
    """DART noise std on executed actions when a collection does not say (tenet-collect)."""
    resets_repeat: bool = False
    """True where a reset seed does not move the start state (the goal variation fixes it, as in
    Meta-World), so a deterministic expert without DART noise replays an episode exactly every
    n_variations episodes."""

    @property
    def shard_family(self) -> str:
        """Whose demo shards this suite reads: its own, unless a task of the same name is the same
        episode in another suite too (ML1's sampled goals), so one collection serves them all."""
        return self.name

    def collection(self, episodes: int | None, dart: float | None) -> tuple[int, float]:
        """Expert episodes per task and DART noise of a collection: the given ones, else the suite's."""
        return (self.default_episodes if episodes is None else episodes,
                self.default_dart if dart is None else dart)

    def repeated_episodes(self, task: str, episodes: int, dart: float) -> int:
        """How many of a task's `episodes` (a collection's, on the train variations) replay an
        earlier one exactly: a scripted expert on a repeated variation, with no noise."""
        if not self.resets_repeat or dart > 0:
            return 0
        return max(0, int(episodes) - self.n_variations(task, "train"))

    @property
    def keeps_failed_episodes(self) -> bool:
        """Return-only suites train on every episode: there is no success to filter by."""
        return self.metric != "success"

    # -- validation -------------------------------------------------------------------------
    def check_task(self, name: str) -> None:
        """Raise a TenetError naming a few valid tasks if `name` is not one of this suite's."""
        if name not in self._task_set():
            few = ", ".join(self.task_names[:4])
            raise TenetError(
                f"unknown task {name!r} for suite {self.name} ({len(self.task_names)} tasks, e.g. {few}, ...)"
            )

    def task_index(self, name: str) -> int:
        """Index of a task in `task_names` (the task index used in datasets and checkpoints)."""
        self.check_task(name)
        return self.task_names.index(name)

    def _task_set(self) -> frozenset[str]:
        cached = getattr(self, "_task_set_cache", None)
        if cached is None:
            cached = frozenset(self.task_names)
            self._task_set_cache = cached
        return cached

    def check_split(self, split: str) -> None:
        if split not in SPLITS:
            raise TenetError(f"unknown split {split!r} (expected one of {', '.join(SPLITS)})")
        if split not in self.splits:  # (mt10 / mt50 define "val"; the registry is not imported here)
            raise TenetError(f"suite {self.name} has no {split!r} split (only {', '.join(self.splits)})")

    @staticmethod
    def check_level(level: str) -> None:
        if level not in LEVELS:
            raise TenetError(f"unknown description level {level!r} (expected one of {', '.join(LEVELS)})")

    def check_variation(self, task: str, split: str, variation: int) -> None:
        n = self.n_variations(task, split)
        if not 0 <= int(variation) < n:
            raise TenetError(f"variation {variation} out of range for {task} ({split}: 0..{n - 1})")

    # -- hooks ------------------------------------------------------------------------------
    def descriptions(self, task: str, level: str) -> list[str]:
        raise NotImplementedError

    def make_env(self, task: str, split: str, variation: int):
        raise NotImplementedError

    def n_variations(self, task: str, split: str) -> int:
        raise NotImplementedError

    # -- evaluation hooks (evaluate.py) ------------------------------------------------------
    def rollout_options(self) -> dict[str, Any]:
        """Extra arguments of evaluate.run_episode: what to record per episode for `summarize`."""
        return {}

    def instructed(self, task: str, sentence: str | None = None) -> float | None:
        """The number a task's sentences ask for (None: the goal is no number).  For a free-form
        `sentence` evaluated on `task`, the number it names where it names one."""
        return None

    def summarize(self, episodes: list[dict], task: str, instructed: float | None = None) -> dict:
        """The metrics of one (level, task) cell of evaluation; `instructed` as from `instructed`."""
        if self.metric == "return":
            return summarize_returns(episodes)
        return summarize_success(episodes)

    # -- helpers ----------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """A small JSON-able summary (for logs, checkpoints and `--help`-style listings)."""
        return {
            "name": self.name,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "max_steps": self.max_steps,
            "n_tasks": len(self.task_names),
            "n_train_tasks": len(self.train_tasks),
            "n_test_tasks": len(self.test_tasks),
            "metric": self.metric,
        }

    def __repr__(self) -> str:
        return f"<Suite {self.name}: {len(self.task_names)} tasks>"
