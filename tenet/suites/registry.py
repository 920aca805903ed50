"""The suite registry: a suite's name -> "module:Class", data like Gymnasium's registry.

A new benchmark is one suite module, one descriptions file and one line here; nothing in training,
evaluation or export names suites.  Classes are imported on first use, so asking for the Meta-World
suites never imports the locomotion envs and the reverse.

A suite whose class sets `takes_task_count` also answers to "name:N" (e.g. "ml1-pick-place:400":
N tasks, built as `cls(n_tasks=N)`); the class validates N and names the instance, and a count that
gives the suite's default ("ml1-pick-place:50") is the plain suite itself.
"""

from __future__ import annotations

import importlib
from functools import lru_cache

import gymnasium as gym

from tenet.errors import TenetError
from tenet.suites.base import Suite

SUITES: dict[str, str] = {
    "mt10": "tenet.suites.metaworld:MT10Suite",
    "mt50": "tenet.suites.metaworld:MT50Suite",
    "ml1-pick-place": "tenet.suites.metaworld:ML1PickPlaceSuite",
    "cheetah-vel": "tenet.suites.locomotion.suites:CheetahVelSuite",
    "cheetah-dir": "tenet.suites.locomotion.suites:CheetahDirSuite",
    "ant-dir": "tenet.suites.locomotion.suites:AntDirSuite",
}

SUITE_NAMES = tuple(SUITES)

TASK_ENV_ID = "tenet/SuiteTask-v0"
"""One task of any suite as a Gymnasium env (kwargs suite, task, split, variation): what a dataset's
env spec names, so Minari's recover_environment() rebuilds it."""


def parse_suite_name(name: str) -> tuple[str, int | None]:
    """"ml1-pick-place:400" -> ("ml1-pick-place", 400); a plain name -> (name, None)."""
    base, sep, count = str(name).partition(":")
    if not sep:
        return base, None
    try:
        return base, int(count)
    except ValueError:
        raise TenetError(f"suite {name!r}: the task count after ':' must be an integer, e.g. {base}:400") from None


def suite_class(name: str) -> type[Suite]:
    """The class of the suite called `name` (or "name:N"): its dimensions and I/O tables without building it."""
    base, count = parse_suite_name(name)
    try:
        module_name, class_name = SUITES[base].split(":")
    except KeyError:
        raise TenetError(f"unknown suite {base!r} (expected one of {', '.join(SUITE_NAMES)})") from None
    cls = getattr(importlib.import_module(module_name), class_name)
    if count is not None and not getattr(cls, "takes_task_count", False):
        with_counts = [n for n in SUITE_NAMES if n != base and getattr(_class_of(n), "takes_task_count", False)]
        raise TenetError(f"suite {base} takes no task count (got {name!r}; suites with one: {', '.join(with_counts)})")
    return cls


def _class_of(name: str) -> type[Suite]:
    module_name, class_name = SUITES[name].split(":")
    return getattr(importlib.import_module(module_name), class_name)


def get_suite(name: str) -> Suite:
    """The suite called `name`, or "name:N" for N tasks (one instance per process and canonical name;
    building it is cheap and lazy)."""
    base, count = parse_suite_name(name)
    suite_class(name)  # an unknown name or a count the suite does not take fails here
    if count is None:
        return _build(base, None)
    suite = _build(base, count)
    return suite if suite.name != base else _build(base, None)  # "ml1-pick-place:50" is the plain suite


@lru_cache(maxsize=None)
def _build(base: str, count: int | None) -> Suite:
    cls = _class_of(base)
    return cls() if count is None else cls(n_tasks=count)


def as_suite(suite: Suite | str) -> Suite:
    """A Suite, given one or its name (library functions accept both)."""
    return suite if isinstance(suite, Suite) else get_suite(str(suite))


def make_task_env(suite: str, task: str, split: str = "train", variation: int = 0) -> gym.Env:
    """The Gymnasium entry point of TASK_ENV_ID."""
    return get_suite(suite).make_env(task, split, int(variation))


def register_task_env() -> None:
    """Register TASK_ENV_ID with Gymnasium (idempotent)."""
    if TASK_ENV_ID not in gym.registry:
        gym.register(id=TASK_ENV_ID, entry_point="tenet.suites.registry:make_task_env", disable_env_checker=True)
