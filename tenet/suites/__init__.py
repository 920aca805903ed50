"""Benchmark suites: tasks, splits, descriptions, env factories and experts.

    from tenet.suites import get_suite, SUITE_NAMES
    suite = get_suite("mt10")
    env = suite.make_env("reach-v3", "train", 0)
"""

from __future__ import annotations

from functools import lru_cache

from tenet.errors import TenetError
from tenet.suites.base import LEVELS, SPLITS, Suite

SUITE_NAMES = ("mt10", "mt50", "ml1-pick-place", "cheetah-vel", "cheetah-dir", "ant-dir")


@lru_cache(maxsize=None)
def get_suite(name: str) -> Suite:
    """The suite called `name` (one instance per process; building it is cheap and lazy)."""
    from tenet.suites import metaworld as mw

    if name in ("mt10", "mt50"):
        return mw.MTSuite(name, mw.mt_task_names(name))
    if name == "ml1-pick-place":
        return mw.ML1PickPlaceSuite()
    if name in ("cheetah-vel", "cheetah-dir", "ant-dir"):
        from tenet.suites import locomotion

        return locomotion.make_suite(name)
    raise TenetError(f"unknown suite {name!r} (expected one of {', '.join(SUITE_NAMES)})")


__all__ = ["LEVELS", "SPLITS", "SUITE_NAMES", "Suite", "get_suite"]
