"""The suite registry: a suite's name -> "module:Class", data like Gymnasium's registry.

A new benchmark is one suite module, one descriptions file and one line here; nothing in training,
evaluation or export names suites.  Classes are imported on first use, so asking for the Meta-World
suites never imports the locomotion envs and the reverse.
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


def suite_class(name: str) -> type[Suite]:
    """The class of the suite called `name`: its dimensions and I/O tables without building it."""
    try:
        module_name, class_name = SUITES[name].split(":")
    except KeyError:
        raise TenetError(f"unknown suite {name!r} (expected one of {', '.join(SUITE_NAMES)})") from None
    return getattr(importlib.import_module(module_name), class_name)


@lru_cache(maxsize=None)
def get_suite(name: str) -> Suite:
    """The suite called `name` (one instance per process; building it is cheap and lazy)."""
    return suite_class(name)()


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
