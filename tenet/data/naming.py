"""Dataset names: one Minari id per suite and collection setting, one shard folder per task set.

e.g. "tenet/mt10-e40-dart0p00-s0-v3": suite, episodes per task, DART sigma, seed, and the suite's
`dataset_version`; an expert other than the suite's default adds "-x<tag>", a policy-guided
collection "-g<guide tag>", a task subset "-t<crc32>" (the shards leave the subset out, so a subset
reuses a full collection's shards).  A suite with a task count ("ml1-pick-place:400") is named
"ml1-pick-place-n400": Minari ids allow no ':' and each N has its own task list, so its own dataset.
Shards are kept by the suite's `shard_family`: task k of every sampled N is the same episode
(the same goal and seeds), so all of them share "ml1-pick-place-nsampled-..." shards and a
smaller N assembles from a larger one's collection.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any

from tenet.errors import TenetError
from tenet.paths import cache_dir
from tenet.suites import as_suite

NAMESPACE = "tenet"


def resolve_tasks(suite, tasks: list[str] | None) -> list[str]:
    """Requested tasks in suite order (default: the suite's train tasks), validated."""
    if tasks is None:
        return list(suite.train_tasks)
    if not tasks:
        raise TenetError("empty task list")
    for t in tasks:
        suite.check_task(t)
    wanted = set(tasks)
    return [t for t in suite.task_names if t in wanted]


def suite_slug(suite_name: str) -> str:
    """A suite's name as a file/dataset name part: "ml1-pick-place:400" -> "ml1-pick-place-n400"."""
    base, sep, count = str(suite_name).partition(":")
    return f"{base}-n{count}" if sep else base


def dataset_name(suite_name: str, episodes_per_task: int, dart_sigma: float, seed: int,
                 tasks: list[str] | None = None, default_tasks: list[str] | None = None,
                 guide_tag: str = "", expert_tag: str = "") -> str:
    """e.g. "mt10-e40-dart0p00-s0"; an expert other than the suite's default adds "-x<expert tag>"
    (Ant-Dir's PPO expert: "ppo" + its file's hash), a policy-guided collection "-g<guide tag>", a
    task subset "-t<crc32 of the sorted names>".

    Minari ids allow only [-_A-Za-z0-9] in the name, so the decimal point of sigma becomes "p".
    """
    sigma = f"{float(dart_sigma):.2f}".replace(".", "p").replace("-", "m")
    name = f"{suite_slug(suite_name)}-e{int(episodes_per_task)}-dart{sigma}-s{int(seed)}"
    if expert_tag:
        name += f"-x{expert_tag}"
    if guide_tag:
        name += f"-g{guide_tag}"
    if tasks is not None and default_tasks is not None and sorted(tasks) != sorted(default_tasks):
        name += f"-t{zlib.crc32(','.join(sorted(tasks)).encode()):08x}"
    return name


def dataset_id(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
               tasks: list[str] | None = None, guide_tag: str = "", expert_tag: str = "") -> str:
    """The Minari id, e.g. "tenet/mt10-e40-dart0p00-s0-v1" (the suite's `dataset_version`)."""
    s = as_suite(suite)
    chosen = resolve_tasks(s, tasks)
    name = dataset_name(s.name, episodes_per_task, dart_sigma, seed, chosen, list(s.train_tasks), guide_tag,
                        expert_tag)
    return f"{NAMESPACE}/{name}-v{s.dataset_version}"


def shard_dir(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
              guide_tag: str = "", expert_tag: str = "") -> Path:
    """Where a task's shard lives: shared by every task subset of the same collection settings."""
    s = as_suite(suite)
    name = dataset_name(s.shard_family, episodes_per_task, dart_sigma, seed, guide_tag=guide_tag,
                        expert_tag=expert_tag)
    return cache_dir() / "demos" / f"{name}-v{s.dataset_version}"
