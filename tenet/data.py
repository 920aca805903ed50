"""Expert demonstrations: collect (cached, resumable, optionally DART-noised) and load as arrays.

Collection runs each task's expert for `episodes_per_task` episodes (episode k of a task uses
train variation k mod n_variations), stopping `suite.post_success_steps` steps after the first
success (Meta-World: 20, so the demos show what to do at the goal), at the env's own termination
(a fallen ant) or after max_steps. Which episodes training keeps is the suite's call: success
suites (Meta-World) keep successful ones, return suites (locomotion, `suite.metric == "return"`)
keep every episode (`only_success=None`, the default, asks the suite). DART:
the executed action is clip(label + N(0, sigma^2), -1, 1) from a per-task seeded RNG, while the
stored label stays the clean expert action clipped to [-1, 1].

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
import time
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tenet.errors import TenetError
from tenet.paths import cache_dir

NAMESPACE = "tenet"
SHARD_FORMAT = 1


def minari_root() -> Path:
    return cache_dir() / "minari"


def _use_local_minari() -> Any:
    """Import minari with its datasets directory inside our cache (read at every call)."""
    os.environ["MINARI_DATASETS_PATH"] = str(minari_root())
    import minari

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


# -- naming ---------------------------------------------------------------------------------------

def _suite(suite: Any):
    from tenet.suites import Suite, get_suite

    return suite if isinstance(suite, Suite) else get_suite(str(suite))


def _resolve_tasks(suite, tasks: list[str] | None) -> list[str]:
    """Requested tasks in suite order (default: the suite's train tasks), validated."""
    if tasks is None:
        return list(suite.train_tasks)
    if not tasks:
        raise TenetError("empty task list")
    for t in tasks:
        suite.check_task(t)
    wanted = set(tasks)
    return [t for t in suite.task_names if t in wanted]


def dataset_name(suite_name: str, episodes_per_task: int, dart_sigma: float, seed: int,
                 tasks: list[str] | None = None, default_tasks: list[str] | None = None,
                 guide_tag: str = "", expert_tag: str = "") -> str:
    """e.g. "mt10-e40-dart0p00-s0"; an expert other than the suite's default adds "-x<expert tag>"
    (Ant-Dir's PPO expert: "ppo" + its file's hash), a policy-guided collection "-g<guide tag>", a
    task subset "-t<crc32 of the sorted names>".

    Minari ids allow only [-_A-Za-z0-9] in the name, so the decimal point of sigma becomes "p".
    """
    sigma = f"{float(dart_sigma):.2f}".replace(".", "p").replace("-", "m")
    name = f"{suite_name}-e{int(episodes_per_task)}-dart{sigma}-s{int(seed)}"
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
    s = _suite(suite)
    chosen = _resolve_tasks(s, tasks)
    name = dataset_name(s.name, episodes_per_task, dart_sigma, seed, chosen, list(s.train_tasks), guide_tag,
                        expert_tag)
    return f"{NAMESPACE}/{name}-v{s.dataset_version}"


def shard_dir(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
              guide_tag: str = "", expert_tag: str = "") -> Path:
    """Where a task's shard lives: shared by every task subset of the same collection settings."""
    s = _suite(suite)
    name = dataset_name(s.name, episodes_per_task, dart_sigma, seed, guide_tag=guide_tag, expert_tag=expert_tag)
    return cache_dir() / "demos" / f"{name}-v{s.dataset_version}"


def _check_args(episodes_per_task: int, dart_sigma: float) -> None:
    if int(episodes_per_task) < 1:
        raise TenetError(f"episodes per task must be >= 1 (got {episodes_per_task})")
    if not (0.0 <= float(dart_sigma) < 10.0) or not np.isfinite(dart_sigma):
        raise TenetError(f"dart sigma must be in [0, 10) (got {dart_sigma})")


# -- one episode, one task ------------------------------------------------------------------------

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


def _write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def collect_task(suite_name: str, task: str, episodes: int, dart_sigma: float, seed: int,
                 shard: str | Path | None = None, prior=None, prior_iterations: int = 1,
                 expert_choice: str = "", on_episode=None) -> dict[str, Any]:
    """Collect one task's episodes (in a worker or inline); writes `shard` if given; `prior`
    (obs -> action, picklable) guides the expert (locomotion's policy-guided MPPI) with
    `prior_iterations` planner iterations per step; `expert_choice` names an expert other than the
    suite's default (Ant-Dir: "ppo" or a PPO expert file)."""
    from tenet.suites import get_suite

    suite = get_suite(suite_name)
    if expert_choice:
        expert = suite.expert(task, expert=expert_choice)
    elif prior is None:
        expert = suite.expert(task)
    else:
        expert = suite.expert(task, prior=prior, prior_iterations=prior_iterations)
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
        "seconds": np.asarray(seconds),
    }
    for key in ("obs", "label", "action", "reward", "success", "terminated", "truncated"):
        arrays[key] = np.concatenate([e[key] for e in eps])
    if shard is not None:
        _write_npz_atomic(Path(shard), arrays)
    steps = int(arrays["obs_len"].sum() - len(eps))
    ok = float(np.mean([e["success"].max() > 0 for e in eps]))
    ret = float(np.mean([e["reward"].sum() for e in eps]))
    return {"task": task, "success": ok, "mean_return": ret, "steps": steps, "seconds": seconds}


def _collect_job(args: tuple) -> dict[str, Any]:
    """Worker side: one task; each finished episode is reported on the queue (for the bar)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    *job, queue = args
    report = None if queue is None else (lambda task, ok: queue.put(task))
    return collect_task(*job, on_episode=report)


def _shard_episodes(path: Path) -> list[dict[str, np.ndarray]]:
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


# -- the dataset ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Guide:
    """Per-task policies that steer the expert during collection (tenet/guided.py builds them).

    tag names the guided dataset: a hash of the policies' parameters, so the same policies find
    their cached data again and different ones never reuse it."""

    tag: str
    priors: dict[str, Any]  # task -> picklable obs -> action
    iterations: int = 1  # planner iterations per guided step (part of the tag when not 1)


def collect(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
            tasks: list[str] | None = None, workers: int = 1, progress: bool = True,
            guide: Guide | None = None, expert: str = "") -> str:
    """Make sure the dataset exists (collect missing shards, assemble); return its Minari id.
    `expert`: "" for the suite's default expert, else one the suite offers (`Suite.expert_tag`)."""
    s = _suite(suite)
    _check_args(episodes_per_task, dart_sigma)
    chosen = _resolve_tasks(s, tasks)
    tag = guide.tag if guide is not None else ""
    expert_tag = s.expert_tag(expert)
    if expert_tag and guide is not None:
        raise TenetError(f"policy-guided collection steers the {s.expert_name} expert, not {expert!r}")
    unguided = [] if guide is None else [t for t in chosen if t not in guide.priors]
    if unguided:
        raise TenetError(f"the guide has no policy for {', '.join(unguided)}")
    did = dataset_id(s, episodes_per_task, dart_sigma, seed, chosen, tag, expert_tag)
    minari = _use_local_minari()
    if _dataset_path(did).exists():
        return did
    shards = shard_dir(s, episodes_per_task, dart_sigma, seed, tag, expert_tag)  # versioned, like the dataset
    missing = [t for t in chosen if not (shards / f"{t}.npz").exists()]
    if missing:
        _collect_shards(s.name, missing, episodes_per_task, float(dart_sigma), int(seed), shards,
                        workers, progress, total_tasks=len(chosen),
                        guide=guide, expert=expert if expert_tag else "")
    _assemble(minari, s, did, chosen, shards, episodes_per_task, dart_sigma, seed, tag, expert_tag)
    return did


def _collect_shards(suite_name: str, tasks: list[str], episodes: int, sigma: float, seed: int,
                    shards: Path, workers: int, progress: bool, total_tasks: int,
                    guide: Guide | None = None, expert: str = "") -> None:
    from tqdm import tqdm

    from tenet.suites import get_suite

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
        if workers <= 1 or len(jobs) == 1:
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
    import multiprocessing as mp
    from contextlib import ExitStack

    ctx = mp.get_context("spawn")
    with ExitStack() as stack:
        q = stack.enter_context(ctx.Manager()).Queue() if progress else None
        pool = stack.enter_context(ctx.Pool(min(workers, len(jobs))))
        finished: list[dict[str, Any]] = []  # appended by the pool's result thread
        handles = [pool.apply_async(_collect_job, ((*job, q),), callback=finished.append) for job in jobs]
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


def _drain(q, bar, timeout: float) -> None:
    """Tick the bar once per episode reported on the queue, waiting up to `timeout` for the first."""
    import queue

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


def _dataset_path(did: str) -> Path:
    return minari_root() / did


def _assemble(minari, suite, did: str, tasks: list[str], shards: Path, episodes: int,
              sigma: float, seed: int, guide_tag: str = "", expert_tag: str = "") -> None:
    """Write the Minari dataset into a temporary root, then move it in place in one rename."""
    from minari.data_collector import EpisodeBuffer

    buffers = []
    for task in tasks:
        ti = suite.task_index(task)
        for ep in _shard_episodes(shards / f"{task}.npz"):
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
    final = _dataset_path(did)
    tmp_root = Path(tempfile.mkdtemp(dir=cache_dir(), prefix="minari-tmp-"))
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
        from minari.namespace import create_namespace

        try:
            create_namespace(NAMESPACE, description="TeNet expert demonstrations (local)")
        except ValueError:
            pass  # created concurrently


def _create(minari, did, buffers, suite, tasks, episodes, sigma, seed, guide_tag="", expert_tag="") -> None:
    import gymnasium as gym

    minari.create_dataset_from_buffers(
        dataset_id=did,
        buffer=buffers,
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


def load_demos(suite: Any, episodes_per_task: int, dart_sigma: float = 0.0, seed: int = 0,
               tasks: list[str] | None = None, workers: int = 1, progress: bool = True,
               only_success: bool | None = None, guide: Guide | None = None, expert: str = "") -> Demos:
    """Collect if missing (cached, resumable), then load; `only_success=None`: the suite decides
    (successful episodes only for success suites, every episode for return-only suites)."""
    s = _suite(suite)
    did = collect(s, episodes_per_task, dart_sigma, seed, tasks, workers, progress, guide, expert)
    return read_dataset(did, s, only_success=only_success)


def read_dataset(did: str, suite: Any, only_success: bool | None = None) -> Demos:
    """Read a collected Minari dataset into flat step arrays (obs/label/action per step).

    only_success: keep successful episodes only; None = the suite's rule (see `keeps_failed_episodes`).
    """
    s = _suite(suite)
    if only_success is None:
        only_success = not s.keeps_failed_episodes
    minari = _use_local_minari()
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
