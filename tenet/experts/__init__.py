"""Experts that produce demonstrations, and the one place that picks a suite's expert.

Experts import suites, never the reverse: a suite names its default expert (`Suite.expert_name`,
data), and `make_expert(suite, task, kind)` builds it: Meta-World's scripted policies (with their
repairs, experts/metaworld.py), the MPPI planner (experts/mppi.py), optionally steered by a policy
prior (policy-guided collection), or for Ant-Dir and Cheetah-Vel a goal-conditioned PPO expert
file (experts/ppo.py).
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from tenet.errors import TenetError
from tenet.experts.metaworld import scripted_expert
from tenet.experts.mppi import MPPIExpert
from tenet.experts.ppo import HeadingPolicy, PPOExpert, check_expert_fits, load_expert, resolve_ppo_expert, suite_frame
from tenet.suites.base import Suite


class Expert(Protocol):
    """A scripted (or planning) expert; `env` is the suite's env, for experts that need internals."""

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray: ...


def _ppo_policy(suite: Suite, kind: str) -> HeadingPolicy | None:
    """None for the suite's default expert ("" or its `expert_name`); else the PPO expert file's
    policy ("ppo" = the shipped one), which only the suites of `suite_frame` take."""
    if kind in ("", suite.expert_name):
        return None
    if suite.expert_name != "mppi":
        raise TenetError(f"suite {suite.name} has only the {suite.expert_name} expert (got --expert {kind!r})")
    try:
        suite_frame(suite)
    except TenetError:
        raise TenetError(f"suite {suite.name} has only the {suite.expert_name} expert (the PPO expert "
                         f"serves ant-dir, cheetah-vel and cheetah-dir; got --expert {kind!r})") from None
    path = resolve_ppo_expert(suite.name, kind)
    policy = load_expert(path)
    check_expert_fits(suite, policy, str(path))
    return policy


def expert_tag(suite: Suite, kind: str) -> str:
    """The dataset-name tag of a chosen expert: "" for the suite's default one; for "ppo" or a PPO
    expert file (Ant-Dir, Cheetah-Vel, Cheetah-Dir) "ppo" + the first 10 hex digits of the file's sha256, so
    a retrained expert never reuses cached data.  A TenetError for an expert the suite lacks."""
    policy = _ppo_policy(suite, kind)
    return "" if policy is None else "ppo" + policy.sha256[:10]


def make_expert(suite: Suite, task: str, kind: str = "", prior: Callable[[np.ndarray], np.ndarray] | None = None,
                prior_iterations: int = 1) -> Expert:
    """The expert for one task of `suite`.

    kind: "" for the suite's default; "ppo" or a PPO expert file for the locomotion suites.
    prior (obs -> action, locomotion only) makes the MPPI expert policy-guided, with
    `prior_iterations` planner iterations per step."""
    suite.check_task(task)
    policy = _ppo_policy(suite, kind)
    if suite.expert_name == "metaworld-scripted":
        return scripted_expert(suite.env_name(task), goal_hidden=suite.goal_hidden)
    if policy is not None:
        if prior is not None:
            raise TenetError(f"policy-guided collection steers the MPPI expert, not {kind!r}")
        return PPOExpert(policy, suite.goal(task))
    if prior is None:
        return MPPIExpert.for_suite(suite.name)
    return MPPIExpert.for_suite(suite.name, prior=prior, prior_iterations=prior_iterations)


__all__ = ["Expert", "expert_tag", "make_expert"]
