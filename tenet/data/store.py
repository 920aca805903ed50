"""Dataset storage: per-task shards (npz, atomic) and the assembled local Minari dataset, and
reading it back as flat step arrays (`Demos`).

Cache layout (root = cache_dir()):
    demos/<dataset name>-vN/<task>.npz  one shard per task, written atomically; a shard that exists
                                        is done, so an interrupted collection resumes there. The
                                        name leaves out the task subset ("-t..."): a task's shard
                                        does not depend on which other tasks were asked for (per-
                                        task seeds), so a subset reuses the full collection's shards
    minari/tenet/<dataset name>-vN/     the assembled Minari dataset (MINARI_DATASETS_PATH =
                                        cache_dir()/minari), built once every shard exists and
                                        reused afterwards, never overwritten

Minari episode layout: observations (T+1, obs_dim) float64 (reset obs first), actions (T, act_dim)
float32 (executed), rewards, terminations (True at the last recorded step after a success), truncations (True at
max_steps); infos are aligned with observations (T+1 rows): label_action (clean expert action at
that observation; the last row is the label at the final observation, never executed), success
(reached at that observation), task_index, variation. The episode's options attribute also holds
task, task_index and variation.

We do not use minari's DataCollector (it needs jax); episodes are written as EpisodeBuffers with
minari.create_dataset_from_buffers (needs only h5py).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, BinaryIO

import gymnasium as gym
import minari
import numpy as np
from minari.data_collector import EpisodeBuffer
from minari.namespace import create_namespace

from tenet.data.naming import NAMESPACE
from tenet.errors import TenetError
from tenet.paths import cache_dir
from tenet.suites import as_suite
from tenet.suites.registry import TASK_ENV_ID
from tenet.workers import remove_abandoned, temporary_prefix

SHARD_FORMAT = 1
SHARD_TEMPORARY = ".tmp-"  # a shard being written: .tmp-<pid>-<task>....tmp
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the zip format's earliest date, in every shard entry


def minari_root() -> Path:
    return cache_dir() / "minari"


def use_local_minari() -> Any:
    """minari, with its datasets directory inside our cache (minari reads the variable at every call)."""
    os.environ["MINARI_DATASETS_PATH"] = str(minari_root())
    return minari


@dataclass
class Demos:
    obs: np.ndarray  # (N, obs_dim) float32, the policy's observation
    label: np.ndarray  # (N, act_dim) float32, clean expert action clipped to [-1, 1]
    action: np.ndarray  # (N, act_dim) float32, executed action (noisy under DART)
    task_index: np.ndarray  # (N,) int64 into task_names
    episode_index: np.ndarray  # (N,) int64, Minari episode id
    task_names: list[str]  # the suite's full task list (task_index indexes it)
    success_rate: dict[str, float]  # per collected task, expert success ("ever") during collection
    dataset_id: str = ""
    variation: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (N,) per step
    mean_return: dict[str, float] = field(default_factory=dict)  # per collected task, all episodes

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write a shard under a temporary name, then rename it: a shard that exists is complete."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temporary_prefix(SHARD_TEMPORARY) + path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write_npz(fh, arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_npz(fh: BinaryIO, arrays: dict[str, np.ndarray]) -> None:
    """np.savez's layout (np.load reads it), with a fixed date in every zip entry: the same arrays give
    the same bytes, whichever run, process or Ray worker collected them (np.savez stamps the clock)."""
    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, value in arrays.items():
            entry = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_DATE)
            with zf.open(entry, "w", force_zip64=True) as out:  # force_zip64 as np.savez (gh-10776)
                np.lib.format.write_array(out, np.asanyarray(value), allow_pickle=False)


def shard_episodes(path: Path) -> list[dict[str, np.ndarray]]:
    with np.load(path) as z:
        if int(z["format"]) != SHARD_FORMAT:
            raise TenetError(f"demo shard {path} has an unknown format; delete it")
        d = {k: z[k] for k in z.files}
    out, o, a = [], 0, 0
    for i, n in enumerate(d["obs_len"]):
        t = int(n) - 1
        out.append({
            "obs": d["obs"][o:o + n], "label": d["label"][o:o + n], "success": d["success"][o:o + n],
            "action": d["action"][a:a + t], "reward": d["reward"][a:a + t],
            "terminated": d["terminated"][a:a + t], "truncated": d["truncated"][a:a + t],
            "variation": int(d["variation"][i]),
        })
        o += int(n)
        a += t
    return out


def dataset_path(did: str) -> Path:
    return minari_root() / did


def assemble(minari, suite, did: str, tasks: list[str], shards: Path, episodes: int,
              sigma: float, seed: int, guide_tag: str = "", expert_tag: str = "") -> None:
    """Write the Minari dataset into a temporary root, then move it in place in one rename."""
    buffers = []
    for task in tasks:
        ti = suite.task_index(task)
        for ep in shard_episodes(shards / f"{task}.npz"):
            n = len(ep["obs"])
            buffers.append(EpisodeBuffer(
                id=len(buffers),
                options={"task": task, "task_index": ti, "variation": ep["variation"]},
                observations=ep["obs"],
                actions=ep["action"],
                rewards=list(ep["reward"]),
                terminations=list(ep["terminated"]),
                truncations=list(ep["truncated"]),
                infos={
                    "label_action": ep["label"],
                    "success": ep["success"],
                    "task_index": np.full(n, ti, np.int64),
                    "variation": np.full(n, ep["variation"], np.int64),
                },
            ))
    final = dataset_path(did)
    remove_abandoned(cache_dir(), "minari-tmp-")  # left by a run killed while assembling
    tmp_root = Path(tempfile.mkdtemp(dir=cache_dir(), prefix=temporary_prefix("minari-tmp-")))
    try:
        os.environ["MINARI_DATASETS_PATH"] = str(tmp_root)
        with warnings.catch_warnings():  # minari nags about unset author e-mail, env spec, ...
            warnings.simplefilter("ignore", UserWarning)
            _create(minari, did, buffers, suite, tasks, episodes, sigma, seed, guide_tag, expert_tag)
        final.parent.mkdir(parents=True, exist_ok=True)
        if not final.exists():
            os.replace(tmp_root / did, final)
    finally:
        os.environ["MINARI_DATASETS_PATH"] = str(minari_root())
        shutil.rmtree(tmp_root, ignore_errors=True)
    ns = minari_root() / NAMESPACE / "namespace_metadata.json"
    if not ns.exists():
        try:
            create_namespace(NAMESPACE, description="TeNet expert demonstrations (local)")
        except ValueError:
            pass  # created concurrently


def _create(minari, did, buffers, suite, tasks, episodes, sigma, seed, guide_tag="", expert_tag="") -> None:
    minari.create_dataset_from_buffers(
        dataset_id=did,
        buffer=buffers,
        # the env of the first task: each episode's options name its own task and variation
        env=replace(gym.spec(TASK_ENV_ID), kwargs={"suite": suite.name, "task": tasks[0], "split": "train",
                                                   "variation": 0}),
        observation_space=gym.spaces.Box(-np.inf, np.inf, (suite.obs_dim,), np.float64),
        action_space=gym.spaces.Box(-1.0, 1.0, (suite.act_dim,), np.float32),
        algorithm_name=(expert_tag or suite.expert_name) + (f"+guide{guide_tag}" if guide_tag else "")
        + (f"+dart{sigma:g}" if sigma > 0 else ""),
        author="tenet",
        description=json.dumps({
            "suite": suite.name, "tasks": tasks, "task_names": suite.task_names,
            "episodes_per_task": episodes, "dart_sigma": sigma, "seed": seed, "guide": guide_tag,
            "expert": expert_tag or suite.expert_name,
            "split": "train", "variation": "episode k uses train variation k mod n_variations",
        }),
    )


def read_dataset(did: str, suite: Any, only_success: bool | None = None) -> Demos:
    """Read a collected Minari dataset into flat step arrays (obs/label/action per step).

    only_success: keep successful episodes only; None = the suite's rule (see `keeps_failed_episodes`).
    """
    s = as_suite(suite)
    if only_success is None:
        only_success = not s.keeps_failed_episodes
    minari = use_local_minari()
    try:
        ds = minari.load_dataset(did)
    except Exception as exc:  # minari raises FileNotFoundError / ValueError variants
        raise TenetError(f"cannot load dataset {did}: {exc}") from None
    obs, label, action, tidx, eidx, var = [], [], [], [], [], []
    tried: dict[int, list[bool]] = {}
    returns: dict[int, list[float]] = {}
    for ep in ds.iterate_episodes():
        info = ep.infos
        ti = int(info["task_index"][0])
        ok = bool(np.max(info["success"]) > 0)
        tried.setdefault(ti, []).append(ok)
        returns.setdefault(ti, []).append(float(np.sum(ep.rewards)))
        if only_success and not ok:
            continue
        t = len(ep.actions)
        obs.append(np.asarray(ep.observations[:t], np.float32))
        label.append(np.asarray(info["label_action"][:t], np.float32))
        action.append(np.asarray(ep.actions, np.float32))
        tidx.append(np.full(t, ti, np.int64))
        eidx.append(np.full(t, ep.id, np.int64))
        var.append(np.asarray(info["variation"][:t], np.int64))

    def cat(parts, shape, dtype):
        return np.concatenate(parts) if parts else np.zeros(shape, dtype)

    return Demos(
        obs=cat(obs, (0, s.obs_dim), np.float32),
        label=cat(label, (0, s.act_dim), np.float32),
        action=cat(action, (0, s.act_dim), np.float32),
        task_index=cat(tidx, (0,), np.int64),
        episode_index=cat(eidx, (0,), np.int64),
        task_names=list(s.task_names),
        success_rate={s.task_names[i]: float(np.mean(v)) for i, v in sorted(tried.items())},
        dataset_id=did,
        variation=cat(var, (0,), np.int64),
        mean_return={s.task_names[i]: float(np.mean(v)) for i, v in sorted(returns.items())},
    )


def concat_demos(parts: list[Demos]) -> Demos:
    """Datasets of one suite as one (guided training rounds fit the last few together).

    Episode ids are offset so they stay unique; the expert statistics are the last part's (the
    newest expert)."""
    if not parts:
        raise TenetError("no datasets to concatenate")
    offsets = np.cumsum([0] + [int(p.episode_index.max()) + 1 if len(p) else 0 for p in parts[:-1]])
    last = parts[-1]
    return Demos(
        obs=np.concatenate([p.obs for p in parts]),
        label=np.concatenate([p.label for p in parts]),
        action=np.concatenate([p.action for p in parts]),
        task_index=np.concatenate([p.task_index for p in parts]),
        episode_index=np.concatenate([p.episode_index + off for p, off in zip(parts, offsets)]),
        task_names=list(last.task_names),
        success_rate=dict(last.success_rate),
        dataset_id="+".join(p.dataset_id for p in parts),
        variation=np.concatenate([p.variation for p in parts]),
        mean_return=dict(last.mean_return),
    )
