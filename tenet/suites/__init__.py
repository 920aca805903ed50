"""Benchmark suites: tasks, splits, descriptions and env factories.

    from tenet.suites import get_suite, SUITE_NAMES
    suite = get_suite("mt10")
    env = suite.make_env("reach-v3", "train", 0)
"""

from __future__ import annotations

from tenet.suites.base import LEVELS, SPLITS, Suite
from tenet.suites.registry import SUITE_NAMES, as_suite, get_suite, suite_class

__all__ = ["LEVELS", "SPLITS", "SUITE_NAMES", "Suite", "as_suite", "get_suite", "suite_class"]
