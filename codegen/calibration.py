"""Calibration data for int8 export: the instructed task's expert states, from the local dataset.

The int8 activation scales are fitted on real states of the task the sentence instructs (the
task of its nearest training description): `quantize.CALIBRATION_EPISODES` expert episodes of it,
seed `quantize.CALIBRATION_SEED`, read through `tenet.data.collect.load_demos` (collected
deterministically and cached on first use: a minute or more, announced on stderr with a
progress bar). This is the one module of the exporter that touches datasets and simulators;
`quantize` itself is numpy only.
"""

from __future__ import annotations

import sys
from functools import lru_cache

import numpy as np

from tenet.cli import printable
from tenet.codegen.instantiate import ConcretePolicy
from tenet.codegen.quantize import (CALIBRATION_EPISODES, CALIBRATION_SEED, QuantizedPolicy, quantize,
                                    quantize_supplied)
from tenet.data.collect import load_demos
from tenet.data.naming import dataset_id
from tenet.data.store import dataset_path
from tenet.errors import TenetError
from tenet.suites import get_suite


@lru_cache(maxsize=16)
def _expert_states(suite_name: str, task: str, episodes: int, seed: int, progress: bool = False,
                   prog: str = "tenet-export") -> tuple[np.ndarray, str]:
    suite = get_suite(suite_name)
    did = dataset_id(suite, episodes, 0.0, seed, [task])
    collecting = not dataset_path(did).exists()
    if collecting and progress:  # a minute or more of simulation: say so first, then show a bar
        own = "; --calibration OBS.npy gives your own states" if prog in ("tenet-export", "tenet-bench") else ""
        print(f"{prog}: int8 calibration: collecting {episodes} expert episodes of {printable(task)} "
              f"(seed {seed}; cached for later runs{own})", file=sys.stderr, flush=True)
    demos = load_demos(suite, episodes_per_task=episodes, tasks=[task], seed=seed,
                       progress=collecting and progress)
    obs = np.asarray(demos.obs, dtype=np.float32)
    if obs.shape[0] == 0:
        raise TenetError(f"calibration data cannot be obtained: no successful expert episode of {task}")
    return obs, f"{obs.shape[0]} states of {episodes} expert episodes of {task} ({did}, seed {seed})"


def calibration_observations(policy: ConcretePolicy, episodes: int | None = None,
                             seed: int | None = None, progress: bool = False,
                             prog: str = "tenet-export") -> tuple[np.ndarray, str]:
    """States of the instructed task (nearest training task) from the local expert dataset, and a
    one-line description. TenetError "calibration data cannot be obtained: ..." if impossible.

    When the dataset has to be collected first (a minute or more) and `progress` is set, one
    line on stderr says so, then a progress bar counts the episodes."""
    task = policy.nearest.task
    episodes = CALIBRATION_EPISODES if episodes is None else episodes
    seed = CALIBRATION_SEED if seed is None else seed
    try:
        suite = get_suite(policy.suite)
    except TenetError as exc:
        raise TenetError(f"calibration data cannot be obtained: {exc}") from None
    if task not in suite.task_names:
        raise TenetError(
            f"calibration data cannot be obtained: the nearest training task '{task}' is not a task of "
            f"suite {policy.suite} (give observations with --calibration OBS.npy)"
        )
    try:
        return _expert_states(policy.suite, task, int(episodes), int(seed), bool(progress), prog)
    except TenetError as exc:
        msg = str(exc)
        if not msg.startswith("calibration data cannot be obtained"):
            msg = f"calibration data cannot be obtained: {msg}"
        raise TenetError(msg) from None
    except Exception as exc:  # simulator or dataset failure: one line for the user
        raise TenetError(f"calibration data cannot be obtained: {type(exc).__name__}: {exc}") from None


def quantize_policy(policy: ConcretePolicy, calibration: np.ndarray | None = None, progress: bool = True,
                    prog: str = "tenet-export") -> QuantizedPolicy:
    """Quantise with the instructed task's expert states (collected with a notice and a progress
    bar where not cached yet, unless `progress` is False), or with the given observations."""
    if calibration is not None:
        return quantize_supplied(policy, calibration)
    obs, description = calibration_observations(policy, progress=progress, prog=prog)
    return quantize(policy, obs, description)
