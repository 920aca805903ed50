"""Yaw-rotation data augmentation for Ant-Dir (`tenet-train --rotate`): every episode teaches
every training heading.

Why: the ant on a flat floor has the same dynamics and reward after a rotation about the vertical
(tenet/suites/locomotion/symmetry.py), so a state rotated by psi with its action kept is as good for
heading theta + psi as the original was for theta.  E episodes per heading over K headings become
E * K per heading, without another expert call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tenet.cli.options import option
from tenet.data.store import Demos
from tenet.suites import Suite
from tenet.suites.locomotion.symmetry import check_yaw_symmetric, rotate_ant_observations


@dataclass
class RotateOptions:
    rotate: bool = option(False, "Ant-Dir: fit every task on all training states rotated about the vertical into "
                                 "its heading (the ant's dynamics and reward are yaw-invariant; "
                                 "tenet/suites/locomotion/symmetry.py): tasks x the data")


def augment_by_rotation(demos: Demos, suite: Suite, tasks: list[str]) -> Demos:
    """Every state of `tasks` rotated into each task's heading: len(tasks) times the states, each
    labelled with its own expert action.  Episode ids stay those of the source episode."""
    check_yaw_symmetric(suite)
    heading = {demos.task_names.index(t): np.radians(suite.goal(t)) for t in tasks}
    keep = np.isin(demos.task_index, list(heading))
    obs, label, action = demos.obs[keep], demos.label[keep], demos.action[keep]
    source = np.array([heading[int(i)] for i in demos.task_index[keep]])
    episodes = demos.episode_index[keep]
    variation = demos.variation[keep] if len(demos.variation) == len(demos.obs) else np.zeros(0, np.int64)
    parts_obs, parts_task = [], []
    for index, theta in heading.items():
        parts_obs.append(rotate_ant_observations(obs, theta - source))
        parts_task.append(np.full(len(obs), index, np.int64))
    k = len(heading)
    return Demos(
        obs=np.concatenate(parts_obs), label=np.tile(label, (k, 1)), action=np.tile(action, (k, 1)),
        task_index=np.concatenate(parts_task), episode_index=np.tile(episodes, k),
        task_names=list(demos.task_names), success_rate=dict(demos.success_rate),
        dataset_id=demos.dataset_id + "+rotated", variation=np.tile(variation, k),
        mean_return=dict(demos.mean_return),
    )
