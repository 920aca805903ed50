"""Expert demonstrations: collect (cached, resumable, optionally DART-noised) into the store.

Collection runs each task's expert for `episodes_per_task` episodes (episode k of a task uses
train variation k mod n_variations), stopping `suite.post_success_steps` steps after the first
success (Meta-World: 20, so the demos show what to do at the goal), at the env's own termination
(a fallen ant) or after max_steps. Which episodes training keeps is the suite's call: success
suites (Meta-World) keep successful ones, return suites (locomotion, `suite.metric == "return"`)
keep every episode (`only_success=None`, the default, asks the suite). DART:
the executed action is clip(label + N(0, sigma^2), -1, 1) from a per-task seeded RNG, while the
stored label stays the clean expert action clipped to [-1, 1].  Storage and its layout: store.py.
Tasks run inline, on a pool of spawned workers, or as Ray tasks (`ray=`, tenet/ray_backend.py), with
the same shards, byte for byte, whichever ran them.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import time
import zlib
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from tenet import ray_backend
from tenet.data.naming import dataset_id, resolve_tasks, shard_dir
from tenet.data.store import SHARD_FORMAT, SHARD_TEMPORARY, Demos, assemble, dataset_path, read_dataset, use_local_minari, write_npz_atomic
from tenet.errors import TenetError
from tenet.experts import expert_tag as suite_expert_tag
from tenet.experts import make_expert
from tenet.suites import as_suite, get_suite
from tenet.workers import die_with_parent, remove_abandoned


def _check_args(episodes_per_task: int, dart_sigma: float, workers: int = 1) -> None:
    if int(workers) < 1:
        raise TenetError(f"workers must be >= 1 (got {workers})")
    if int(episodes_per_task) < 1:
        raise TenetError(f"episodes per task must be >= 1 (got {episodes_per_task})")
    if not (0.0 <= float(dart_sigma) < 10.0) or not np.isfinite(dart_sigma):
        raise TenetError(f"dart sigma must be in [0, 10) (got {dart_sigma})")


def repeat_warning(suite: Any, episodes: int, dart_sigma: float, tasks: list[str] | None = None) -> str | None:
    """The warning for a collection whose later episodes replay earlier ones exactly, byte for
    byte (more episodes than train variations, no noise, deterministic resets); None if none do."""
    s = as_suite(suite)
    names = resolve_tasks(s, tasks)
    repeated = max((s.repeated_episodes(t, episodes, dart_sigma) for t in names), default=0)
    if repeated == 0:
        return None
    distinct = episodes - repeated
    return (f"{s.name} has {distinct} train variations per task and resets that do not move its objects: "
            f"with --dart 0 episodes {distinct + 1}-{episodes} of each task replay episodes 1-{repeated} "
            f"exactly (DART noise, --dart > 0, makes every episode its own)")


def task_rng(seed: int, task: str) -> np.random.Generator:
    """Per-task RNG: the same noise whatever the worker count or the task subset."""
    return np.random.default_rng([int(seed), zlib.crc32(task.encode())])


def run_episode(env, expert, rng: np.random.Generator | None, dart_sigma: float, max_steps: int,
                reset_seed: int | None = None, post_success_steps: int = 0) -> dict[str, np.ndarray]:
    """One expert episode until `post_success_steps` after the first success, or max_steps.

    The steps after the first success show the policy what to do right at the goal (evaluation
    stops at the first success, but a policy that arrives slightly off needs those states).
    Arrays in the Minari layout above."""
    obs, _ = env.reset(seed=reset_seed)
    observations, labels, actions, rewards, successes = [obs], [], [], [], [0.0]
    terminated = truncated = False
    first_success: int | None = None
    while True:
        label = expert.act(obs, env)  # clean, clipped
        labels.append(label)
        if terminated or truncated:
            break
        if dart_sigma > 0.0:
            assert rng is not None
            executed = np.clip(label + rng.normal(0.0, dart_sigma, size=label.shape), -1.0, 1.0)
        else:
            executed = label
        executed = executed.astype(np.float32)
        obs, reward, env_terminated, truncated, info = env.step(executed)
        success = float(info.get("success", 0.0))  # locomotion has returns, no success
        if success > 0.0 and first_success is None:
            first_success = len(actions)
        done_after_success = first_success is not None and len(actions) - first_success >= post_success_steps
        terminated = bool(env_terminated) or done_after_success  # a fallen ant ends its episode too
        truncated = bool(truncated) and not terminated
        observations.append(obs)
        actions.append(executed)
        rewards.append(reward)
        successes.append(success)
    n = len(actions)
    term = np.zeros(n, bool)
    trunc = np.zeros(n, bool)
    term[-1], trunc[-1] = terminated, truncated
    return {
        "obs": np.asarray(observations, np.float64),
        "label": np.asarray(labels, np.float32),
        "action": np.asarray(actions, np.float32).reshape(n, -1),
        "reward": np.asarray(rewards, np.float64),
        "success": np.asarray(successes, np.float64),
        "terminated": term,
        "truncated": trunc,
    }


def collect_task(suite_name: str, task: str, episodes: int, dart_sigma: float, seed: int,
                 shard: str | Path | None = None, prior=None, prior_iterations: int = 1,
                 expert_choice: str = "", on_episode=None) -> dict[str, Any]:
    """Collect one task's episodes (in a worker or inline); writes `shard` if given; `prior`
    (obs -> action, picklable) guides the expert (locomotion's policy-guided MPPI) with
    `prior_iterations` planner iterations per step; `expert_choice` names an expert other than the
    suite's default (Ant-Dir: "ppo" or a PPO expert file)."""
    arrays, summary = task_shard(suite_name, task, episodes, dart_sigma, seed, prior, prior_iterations,
                                 expert_choice, on_episode)
    if shard is not None:
        write_npz_atomic(Path(shard), arrays)
    return summary


def task_shard(suite_name: str, task: str, episodes: int, dart_sigma: float, seed: int, prior=None,
               prior_iterations: int = 1, expert_choice: str = "",
               on_episode=None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """One task's shard arrays and its summary, written by the caller (`collect_task`, or the Ray
    driver, so a worker killed mid-task never leaves a shard). The arrays hold no clock reading:
    the same seeds give the same shard bytes (store.write_npz) however the task was run."""
    suite = get_suite(suite_name)
    expert = make_expert(suite, task, expert_choice, prior=prior, prior_iterations=prior_iterations)
    rng = task_rng(seed, task)
    n_var = suite.n_variations(task, "train")
    env = suite.make_env(task, "train", 0)
    eps: list[dict[str, np.ndarray]] = []
    variations: list[int] = []
    t0 = time.perf_counter()
    for k in range(episodes):
        v = k % n_var
        if v != env.variation:
            env.set_variation(v)
        ep = run_episode(env, expert, rng, dart_sigma, suite.max_steps, reset_seed=int(seed) * 100003 + k,
                         post_success_steps=suite.post_success_steps)
        eps.append(ep)
        variations.append(v)
        if on_episode is not None:
            on_episode(task, bool(ep["success"].max() > 0))
    env.close()
    seconds = time.perf_counter() - t0
    arrays: dict[str, np.ndarray] = {
        "format": np.asarray(SHARD_FORMAT),
        "obs_len": np.asarray([len(e["obs"]) for e in eps], np.int64),
        "variation": np.asarray(variations, np.int64),
    }
    for key in ("obs", "label", "action", "reward", "success", "terminated", "truncated"):
        arrays[key] = np.concatenate([e[key] for e in eps])
    steps = int(arrays["obs_len"].sum() - len(eps))
    ok = float(np.mean([e["success"].max() > 0 for e in eps]))
    ret = float(np.mean([e["reward"].sum() for e in eps]))
    return arrays, {"task": task, "success": ok, "mean_return": ret, "steps": steps, "seconds": seconds}


_REPORTS: Any = None  # a worker's queue for finished episodes (set by _init_worker; None: no bar)


def _init_worker(parent_pid: int, reports: Any) -> None:
    """Pool initializer: die with the parent, one thread, and where to report episodes."""
    global _REPORTS
    die_with_parent(parent_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _REPORTS = reports


def _collect_job(job: tuple) -> dict[str, Any]:
    """Worker side: one task; each finished episode is reported on the queue (for the bar)."""
    reports = _REPORTS
    report = None if reports is None else (lambda task, ok: reports.put(task))
    return collect_task(*job, on_episode=report)


@dataclass(frozen=True)
class Guide:
    """Per-task policies that steer the expert during collection (tenet/recipes/guided.py builds them).

    tag names the guided dataset: a hash of the policies' parameters, so the same policies find
    their cached data again and different ones never reuse it."""

    tag: str
    priors: dict[str, Any]  # task -> picklable obs -> action
    iterations: int = 1  # planner iterations per guided step (part of the tag when not 1)


def collect(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
            tasks: list[str] | None = None, workers: int = 1, progress: bool = True,
            guide: Guide | None = None, expert: str = "", ray: str | None = None) -> str:
    """Make sure the dataset exists (collect missing shards, assemble); return its Minari id.
    `expert`: "" for the suite's default expert, else one the suite offers (`tenet.experts.expert_tag`).
    `ray`: run the missing shards as Ray tasks (ray_backend.LOCAL or a cluster address) instead of
    on `workers` processes; the shards are the same bytes."""
    s = as_suite(suite)
    _check_args(episodes_per_task, dart_sigma, workers)
    if ray is not None:
        ray_backend.check(ray)
    chosen = resolve_tasks(s, tasks)
    tag = guide.tag if guide is not None else ""
    expert_tag = suite_expert_tag(s, expert)
    if expert_tag and guide is not None:
        raise TenetError(f"policy-guided collection steers the {s.expert_name} expert, not {expert!r}")
    unguided = [] if guide is None else [t for t in chosen if t not in guide.priors]
    if unguided:
        raise TenetError(f"the guide has no policy for {', '.join(unguided)}")
    did = dataset_id(s, episodes_per_task, dart_sigma, seed, chosen, tag, expert_tag)
    minari = use_local_minari()
    if dataset_path(did).exists():
        return did
    shards = shard_dir(s, episodes_per_task, dart_sigma, seed, tag, expert_tag)  # versioned, like the dataset
    remove_abandoned(shards, SHARD_TEMPORARY)  # shards half-written by a killed worker
    missing = [t for t in chosen if not (shards / f"{t}.npz").exists()]
    if missing:
        # Ray is joined before the bar shows (a refusal stays one line), and only when shards are missing
        with ray_backend.session(ray) if ray is not None else nullcontext():
            _collect_shards(s.name, missing, episodes_per_task, float(dart_sigma), int(seed), shards,
                            workers, progress, total_tasks=len(chosen),
                            guide=guide, expert=expert if expert_tag else "", ray=ray)
    assemble(minari, s, did, chosen, shards, episodes_per_task, dart_sigma, seed, tag, expert_tag)
    return did


def _collect_shards(suite_name: str, tasks: list[str], episodes: int, sigma: float, seed: int,
                    shards: Path, workers: int, progress: bool, total_tasks: int,
                    guide: Guide | None = None, expert: str = "", ray: str | None = None) -> None:
    """Collect the shards of `tasks` (inline, on `workers` processes, or on the Ray session `ray` names)."""
    by_return = get_suite(suite_name).metric == "return"
    # The bar counts episodes (its ETA is episodes left / observed rate); the postfix shows the
    # last finished task's success rate, or its mean return for return-only suites.
    bar = tqdm(total=len(tasks) * episodes, unit="ep", disable=not progress, dynamic_ncols=True,
               desc=f"{suite_name} demos ({total_tasks - len(tasks)}/{total_tasks} tasks cached)")
    done: dict[str, float] = {}

    def postfix(res: dict[str, Any]) -> None:
        value = res["mean_return"] if by_return else res["success"]
        done[res["task"]] = value
        mean = np.mean(list(done.values()))
        if by_return:
            bar.set_postfix_str(f"{res['task']} return {value:.1f}, mean {mean:.1f}")
        else:
            bar.set_postfix_str(f"{res['task']} {value:.2f}, mean {mean:.3f}")

    jobs = [(suite_name, t, episodes, sigma, seed, str(shards / f"{t}.npz"),
             None if guide is None else guide.priors[t], 1 if guide is None else guide.iterations, expert)
            for t in tasks]
    try:
        if ray is not None:
            _collect_ray(jobs, bar, postfix)
        elif workers <= 1 or len(jobs) == 1:
            for job in jobs:
                postfix(collect_task(*job, on_episode=lambda task, ok: bar.update(1)))
        else:
            _collect_parallel(jobs, workers, progress, bar, postfix)
    finally:
        bar.close()


def _collect_parallel(jobs: list[tuple], workers: int, progress: bool, bar, postfix) -> None:
    """One task per job on a pool of spawned workers; episodes tick the bar as they finish.

    spawn: a clean interpreter per worker (forking a process that holds MuJoCo / torch state is
    fragile); results do not depend on the worker count (per-task RNGs).  A locomotion task is
    minutes of MPPI, so workers report every episode through a queue, not just every task.
    """
    ctx = mp.get_context("spawn")
    q = ctx.Queue() if progress else None  # handed to the workers when they start (no manager process)
    with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(os.getpid(), q)) as pool:
        finished: list[dict[str, Any]] = []  # appended by the pool's result thread
        handles = [pool.apply_async(_collect_job, (job,), callback=finished.append) for job in jobs]
        shown = 0
        while shown < len(jobs):
            _drain(q, bar, timeout=0.5)
            while shown < len(finished):
                postfix(finished[shown])
                shown += 1
            for h in handles:
                if h.ready() and not h.successful():
                    h.get()  # re-raises the worker's exception here
        _drain(q, bar, timeout=0.0)
        bar.update(bar.total - bar.n)  # without a queue (no progress) nothing ticked


def _collect_ray(jobs: list[tuple], bar, postfix) -> None:
    """One Ray task per task (inside a ray_backend.session); the driver writes each returned shard
    (atomically), so a worker killed mid-task leaves nothing and Ray reruns its task. The bar moves
    a task's episodes at a time."""
    for i, (arrays, summary) in ray_backend.unordered(_ray_task_shard, jobs):
        _, _, episodes, _, _, shard, *_ = jobs[i]
        write_npz_atomic(Path(shard), arrays)
        bar.update(episodes)
        postfix(summary)


def _ray_task_shard(suite_name: str, task: str, episodes: int, sigma: float, seed: int, shard: str, prior,
                    prior_iterations: int, expert: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Ray side of a collection job (the pool's job tuple): the shard's arrays, not the file."""
    return task_shard(suite_name, task, episodes, sigma, seed, prior, prior_iterations, expert)


def _drain(q, bar, timeout: float) -> None:
    """Tick the bar once per episode reported on the queue, waiting up to `timeout` for the first."""
    if q is None:
        time.sleep(timeout)
        return
    n = 0
    try:
        q.get(timeout=timeout) if timeout > 0 else q.get_nowait()
        n = 1
        while True:
            q.get_nowait()
            n += 1
    except queue.Empty:
        pass
    if n:
        bar.update(n)


def load_demos(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
               tasks: list[str] | None = None, workers: int = 1, progress: bool = True,
               only_success: bool | None = None, guide: Guide | None = None, expert: str = "") -> Demos:
    """Collect if missing (cached, resumable), then load; `only_success=None`: the suite decides
    (successful episodes only for success suites, every episode for return-only suites)."""
    s = as_suite(suite)
    did = collect(s, episodes_per_task, dart_sigma, seed, tasks, workers, progress, guide, expert)
    return read_dataset(did, s, only_success=only_success)
