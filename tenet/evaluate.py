"""Evaluation protocol (DESIGN.md 3.4): success ever within the horizon on unseen goal variations,
or, for return-only suites (locomotion), the episode return.

A policy is instantiated once per sentence; episode e of a task uses sentence e mod n and test
variation e mod n_variations, so every number covers both held-out wording and held-out goals.
Levels: L0 = held-out canonical sentences, L1 = reworded, L2 = longer and indirect paraphrases;
TRAIN = the training sentences (suite level "l0").  `--split val` (MT10/MT50) runs the same
protocol on the validation variations instead, so `--split val --levels TRAIN` chooses a recipe
without any held-out sentence or test goal.

Return-only suites (`suite.metric == "return"`): per test task the mean return +- std over the
episodes (200 steps, or until an ant falls).  Cheetah-Vel also reports the achieved velocity of
each episode, the mean forward velocity over its last 20 steps (Prompt-DT / the paper), against
the instructed target: per task its mean +- std and the mean |achieved - instructed| over the
episodes.  For a free-form `--instruction`, "instructed" is the speed the sentence names (the env
still rewards the task's own target).  `--plot velocity.png` adds the out-of-distribution
instruction (3.5 m/s, beyond the 3.0 m/s training range, scored but never averaged in) and draws
achieved against instructed velocity (recipes/plot.py).  Ant-Dir also reports the walked heading of
each episode, the direction of the torso's displacement from its first to its last step, and its
angle to the task's heading (mean over the episodes): it tells a policy that walks the wrong way
from one that stands.

Cells run inline, on `--workers` spawned processes, or as Ray tasks (`--ray`, tenet/ray_backend.py),
with the same numbers: every cell carries its own seeds.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from tqdm import tqdm

from tenet import ray_backend
from tenet.checkpoint import Checkpoint, load_checkpoint
from tenet.cli import warn
from tenet.cli.options import option
from tenet.errors import TenetError
from tenet.nearest import nearest_training_text
from tenet.paths import cache_dir, check_output_path, write_atomic
from tenet.policy import TorchPolicy
from tenet.quantities import describe, reading_notes
from tenet.recipes.plot import check_plot_path
from tenet.runtime import limit_threads
from tenet.sentence_sets import load_sentence_set
from tenet.suites import Suite, get_suite
from tenet.suites.metrics import VELOCITY_WINDOW, achieved_velocity, walked_heading
from tenet.text import check_instruction, load_encoder
from tenet.workers import die_with_parent

PROG = "tenet-eval"
LEVELS = {"L0": "l0_test", "L1": "l1", "L2": "l2", "TRAIN": "l0"}
"""Evaluation level -> suite description level; TRAIN: the sentences the checkpoint was trained on."""
SENTENCES = "SENTENCES"
"""The level of a `--sentences` set: a cell per sentence, a task's score the mean of its sentences'."""
SPLITS = ("test", "val", "val-wide")
"""Evaluation splits (train is what a checkpoint was fitted on); "val" / "val-wide" where the suite
defines them."""
OOD_VELOCITY = 3.5  # the paper figure's out-of-distribution instruction (training targets <= 3.0)
FOLLOWED = ("velocity_abs_error", "heading_abs_error")
"""Per-cell errors of a goal's number (suite `summarize` hooks); levels and results report their means."""
Policy = Callable[[np.ndarray], np.ndarray]
PolicyFactory = Callable[..., Policy]
"""checkpoint, embedding (d,), sentence=, precision= -> a policy with `.reference` (obs -> act): the
C backend (tenet.codegen.parity.make_c_policy), handed in by the command line."""


def run_episode(env, policy: Policy, max_steps: int, seed: int, velocity_key: str | None = None,
                track_heading: bool = False) -> dict:
    """One rollout; stops at the first success, as Meta-World's own evaluation does.

    velocity_key: info entry holding the step's forward velocity; if given, the result also has
    "achieved_velocity" (see `achieved_velocity`).  track_heading (Ant-Dir): the result also has
    "walked_heading" (`walked_heading` of the torso's x/y from the first step's info to the last's).
    """
    obs, _ = env.reset(seed=seed)
    total, success, steps = 0.0, False, 0
    velocities: list[float] = []
    start = end = (0.0, 0.0)
    for steps in range(1, max_steps + 1):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if velocity_key is not None:
            velocities.append(float(info[velocity_key]))
        if track_heading:
            end = (float(info["x_position"]), float(info["y_position"]))
            start = end if steps == 1 else start
        if info.get("success", 0.0) >= 1.0:
            success = True
            break
        if terminated or truncated:
            break
    result = {"success": success, "steps": steps, "return": total}
    if velocity_key is not None:
        result["achieved_velocity"] = achieved_velocity(velocities)
    if track_heading:
        result["walked_heading"] = walked_heading(start, end)
    return result


def run_episodes(suite: Suite, task: str, policies: Iterable[Policy], seed: int = 0, split: str = "test",
                 goal: float | None = None, velocity_key: str | None = None,
                 track_heading: bool = False) -> list[dict]:
    """Episode e runs the e-th policy on variation e mod n_variations of the split (one env per task);
    `policies` may be a generator, so a long evaluation holds one policy per sentence, not per episode.

    goal: a locomotion goal outside the task set (e.g. 3.5 m/s) instead of `task`'s own env.
    """
    if goal is None:
        n_var = suite.n_variations(task, split)
        env = suite.make_env(task, split, 0)
    else:  # locomotion: every goal shares the same start states
        n_var = suite.n_variations(suite.task_names[0], split)
        env = suite.make_goal_env(goal, split, 0)
    results = []
    try:
        for e, policy in enumerate(policies):
            env.set_variation(e % n_var)
            results.append(run_episode(env, policy, suite.max_steps, seed=seed * 100_003 + e,
                                       velocity_key=velocity_key, track_heading=track_heading))
    finally:
        env.close()
    return results


def parse_levels(text: str) -> list[str]:
    levels = [s.strip().upper() for s in text.split(",") if s.strip()]
    bad = [s for s in levels if s not in LEVELS]
    if not levels or bad:
        raise TenetError(f"unknown level '{bad[0] if bad else text}' (choose from {', '.join(LEVELS)})")
    return levels


@dataclass
class EvalArgs:
    checkpoint: str = option("mt50", "shipped name (mt50) or a checkpoint path (default: mt50)")
    suite: str | None = option(None, "suite to evaluate on (default: the checkpoint's)")
    tasks: str | None = option(None, "comma-separated subset of tasks (default: the suite's test tasks)")
    episodes: int = option(50, "rollouts per task and level (default: 50)")
    levels: str = option("L0", "description levels, e.g. L0,L1,L2, or TRAIN: the training sentences (default: L0)")
    split: str = option("test", "goal variations: test, or val (mt10/mt50: benchmark seed 2, for choosing a recipe "
                                "without the test data), or val-wide (seeds 2-4, 150 goals: to judge one task); "
                                "default: test", choices=SPLITS)
    instruction: str | None = option(None, "evaluate one free-form sentence (needs --task)")
    task: str | None = option(None, "task on which --instruction is evaluated")
    sentences: str | None = option(None, "score every sentence of a set on its own: a JSON file {task: [sentences]}, or "
                                         "a shipped set's name (mt50-everyday-v, mt50-everyday-blind, ...); "
                                         "--episodes rollouts per sentence, in place of --levels")
    encoder: str | None = option(None, "local encoder directory if not where the checkpoint says")
    backend: str = option("torch", "torch, or c: the exported C policy drives the env and torch is compared each step",
                          choices=("torch", "c"))
    precision: str = option("f32", "arithmetic of the C policy with --backend c (default: f32)", choices=("f32", "int8"))
    seed: int = option(0, "evaluation seed (default: 0); the locomotion suites start from fixed test states and "
                          "their policies are deterministic, so there it changes nothing")
    json: str | None = option(None, "write results as JSON to this path")
    plot: str | None = option(None, "cheetah-vel: draw achieved vs instructed velocity (held-out targets and the "
                                    "3.5 m/s out-of-distribution instruction) to this .png/.pdf/.svg (needs matplotlib)")
    ood_velocity: float | None = option(None, f"cheetah-vel: also score this out-of-distribution target speed, m/s, "
                                              f"reported apart (default: {OOD_VELOCITY} with --plot, else none)")
    threads: int = option(1, "torch threads per process (default: 1)")
    workers: int = option(1, "evaluation processes, one task at a time each (default: 1; not used with --ray)")
    ray: str | None = option(None, ray_backend.HELP + "; the same results as the pool's",
                             nargs="?", const=ray_backend.LOCAL, metavar="ADDRESS")


def level_sentences(ckpt: Checkpoint, suite: Suite, task: str, level: str) -> list[str]:
    """A task's sentences at a level; TRAIN: those the checkpoint was trained on, which may be
    fewer than the suite's lists hold today (lists grow; an old checkpoint keeps its own)."""
    if level == "TRAIN":
        own = [text for text, t in zip(ckpt.train_texts, ckpt.train_text_tasks) if t == task]
        if own:
            return own
    return suite.descriptions(task, LEVELS[level])


def trained_tasks(ckpt, suite) -> list[str]:
    """The suite's training tasks this checkpoint saw (a --tasks subset, or all of them)."""
    seen = set(ckpt.train_text_tasks)
    return [t for t in suite.train_tasks if t in seen] or list(suite.train_tasks)


def evaluate(args: EvalArgs, command: str = "tenet-eval", c_policy: PolicyFactory | None = None) -> dict:
    """The whole protocol for one checkpoint; `c_policy` builds the C policies of `--backend c`."""
    if args.episodes <= 0 or args.workers <= 0 or args.threads <= 0:
        raise TenetError("--episodes, --workers and --threads must be positive")
    if args.precision != "f32" and args.backend != "c":
        raise TenetError("--precision int8 needs --backend c (the torch policy is float32)")
    if (args.instruction is None) != (args.task is None):
        raise TenetError("--instruction and --task go together")
    if args.sentences is not None and (args.instruction is not None or args.tasks or args.levels != "L0"):
        raise TenetError("--sentences gives the tasks and sentences itself: not with --instruction, --tasks or --levels")
    if args.backend == "c" and c_policy is None:
        raise TenetError("--backend c needs the exporter (tenet.codegen), which this caller did not hand in")
    if args.json:
        check_output_path(args.json, "--json")
    if args.split not in SPLITS:
        raise TenetError(f"unknown evaluation split {args.split!r} (choose from {', '.join(SPLITS)})")
    if args.ray is not None:
        ray_backend.check(args.ray)
    limit_threads(args.threads)
    levels = parse_levels(args.levels)
    ckpt = load_checkpoint(args.checkpoint)
    suite = get_suite(args.suite or ckpt.suite)
    if (suite.obs_dim, suite.act_dim) != (ckpt.spec.obs_dim, ckpt.spec.act_dim):
        raise TenetError(f"checkpoint is for {ckpt.spec.obs_dim}-d obs / {ckpt.spec.act_dim}-d actions, "
                         f"suite {suite.name} has {suite.obs_dim} / {suite.act_dim}")
    suite.check_split(args.split)
    if args.instruction is not None:
        suite.check_task(args.task)
        tasks = [args.task]
        sentence = check_instruction(args.instruction)
        sentence_sets = {"custom": {args.task: [sentence]}}
        report_quantities(ckpt, sentence)
    elif args.sentences is not None:
        own = load_sentence_set(args.sentences, suite)
        tasks = list(own)
        sentence_sets = {SENTENCES: own}
    else:
        tasks = list(suite.test_tasks)
        if args.tasks:
            tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
            for t in tasks:
                suite.check_task(t)
        sentence_sets = {lvl: {t: level_sentences(ckpt, suite, t, lvl) for t in tasks} for lvl in levels}
    by_return = suite.metric == "return"
    velocity = suite.goal_quantity == "velocity"
    ood = args.ood_velocity if args.ood_velocity is not None else (OOD_VELOCITY if args.plot else None)
    if args.plot:
        if not velocity:
            raise TenetError(f"--plot draws achieved vs instructed velocity: cheetah-vel only (not {suite.name})")
        if args.instruction is not None:
            raise TenetError("--plot covers the held-out targets and cannot be combined with --instruction")
        check_plot_path(args.plot)
    if ood is not None and not velocity:
        raise TenetError(f"--ood-velocity is for cheetah-vel (not {suite.name})")
    if ood is not None and not (np.isfinite(ood) and ood > 0):
        raise TenetError(f"--ood-velocity must be a positive speed in m/s (got {ood})")
    encoder = load_encoder(args.encoder or ckpt.encoder, ckpt.pooling)
    print(f"{PROG}: checkpoint {ckpt.path.name}: grounding {variant(ckpt)}, quantities "
          f"{', '.join(s.name for s in ckpt.quantity_slots) or 'off'}", file=sys.stderr, flush=True)

    own_sentences = args.instruction is not None or args.sentences is not None

    def instructed(task: str, texts: list[str]) -> float | None:
        """What the sentences ask for (the suite's number); a free-form sentence's own."""
        return suite.instructed(task, texts[0] if own_sentences else None)

    def job(level: str, task: str, texts: list[str], **extra) -> Job:
        return Job(level=level, task=task, texts=texts, embeddings=encoder.embed(texts, prog=PROG),
                   episodes=args.episodes, seed=args.seed, checkpoint=str(ckpt.path), suite=suite.name,
                   split=args.split, precision=args.precision, c_policy=c_policy if args.backend == "c" else None,
                   progress=args.workers == 1 and args.ray is None, **extra)

    if args.sentences is not None:  # a cell per sentence
        jobs = [job(SENTENCES, task, [text], instructed=instructed(task, [text]))
                for task in tasks for text in sentence_sets[SENTENCES][task]]
    else:
        jobs = [job(level, task, per_task[task], instructed=instructed(task, per_task[task]))
                for level, per_task in sentence_sets.items() for task in tasks]
    if ood is not None:  # beyond the training range: scored per level, never averaged in
        jobs += [job(level, suite.task_name(ood), suite.goal_descriptions(ood, LEVELS[level]), goal=float(ood),
                     instructed=float(ood), extrapolation=True) for level in sentence_sets]
    results: dict = {"levels": {lvl: {"per_task": {}, "detail": {}} for lvl in sentence_sets}}
    started = time.time()
    runs = (_map(run_job, jobs, args.workers, args.threads) if args.ray is None
            else _map_ray(jobs, args.threads, args.ray, ckpt))
    for job_, detail in zip(jobs, runs):
        cell = results["levels"][job_.level]
        if job_.extrapolation:
            cell.setdefault("extrapolation", {})[job_.task] = detail
        elif job_.level == SENTENCES:
            near = nearest_training_text(ckpt, job_.embeddings[0])
            cell["detail"][f"{job_.task} | {job_.texts[0]}"] = detail
            results.setdefault("sentences", []).append({
                "task": job_.task, "sentence": job_.texts[0],
                "score": detail["mean_return"] if by_return else detail["success"],
                "nearest_task": near.task, "nearest_text": near.text, "nearest_cosine": round(near.cosine, 4)})
        else:
            cell["per_task"][job_.task] = detail["mean_return"] if by_return else detail["success"]
            cell["detail"][job_.task] = detail
        gaps = ""
        if "max_abs_action_delta_c_vs_torch" in detail:
            gaps = (f"  max|C-torch| {detail['max_abs_action_delta_c_vs_torch']:.2e}"
                    f"  max|C-reference| {detail['max_abs_action_delta_c_vs_reference']:.2e}")
        if by_return:
            line = f"return {detail['mean_return']:.1f} +- {detail['std_return']:.1f}"
            if "velocity_abs_error" in detail:
                line += (f"  v {detail['achieved_velocity_mean']:.3f} +- {detail['achieved_velocity_std']:.3f}"
                         f" (instructed {detail['instructed_velocity']:g}, |err| {detail['velocity_abs_error']:.3f})")
            if "heading_abs_error" in detail:
                line += f"  heading |err| {detail['heading_abs_error']:.1f} deg"
        else:
            line = f"success {detail['success']:.2f}"
        said = f"  {job_.texts[0]!r}" if job_.level == SENTENCES else ""
        print(f"{PROG}: [{job_.level}] {job_.task:<28s} {line}{gaps}{said}", file=sys.stderr, flush=True)
    if args.sentences is not None:  # a task's score: the mean of its sentences'
        for task in tasks:
            scores = [r["score"] for r in results["sentences"] if r["task"] == task]
            results["levels"][SENTENCES]["per_task"][task] = float(np.mean(scores))
    for name, level in results["levels"].items():
        # a sentence set's mean weighs every sentence once (its tasks may have different counts)
        scores = ([r["score"] for r in results["sentences"]] if name == SENTENCES
                  else list(level["per_task"].values()))
        if by_return:
            level["mean_return"] = float(np.mean(scores))
            for key in FOLLOWED:
                if all(key in d for d in level["detail"].values()):
                    level[f"mean_{key}"] = float(np.mean([d[key] for d in level["detail"].values()]))
        else:
            level["mean_success"] = float(np.mean(scores))
    if args.backend == "c":
        for key in ("max_abs_action_delta_c_vs_torch", "max_abs_action_delta_c_vs_reference"):
            results[key] = max(d[key] for lvl in results["levels"].values()
                               for d in [*lvl["detail"].values(), *lvl.get("extrapolation", {}).values()])
    first = next(iter(results["levels"].values()))
    if by_return:
        results.update(metric="return", mean_return=first["mean_return"], per_task=first["per_task"])
        results.update({f"mean_{key}": first[f"mean_{key}"] for key in FOLLOWED if f"mean_{key}" in first})
    else:
        results.update(mean_success=first["mean_success"], per_task=first["per_task"])
    results.update(
        settings={
            "checkpoint": str(ckpt.path), "checkpoint_sha256": ckpt.sha256, "suite": suite.name,
            "encoder": encoder.id, "levels": list(sentence_sets), "episodes": args.episodes,
            "seed": args.seed, "train_seed": ckpt.config.get("train_args", {}).get("seed"), "backend": args.backend, "precision": args.precision, "split": args.split,
            "workers": args.workers, **({"ray": args.ray} if args.ray is not None else {}),
            "quantities": [s.name for s in ckpt.quantity_slots] or "off", "grounding": variant(ckpt),
            "instruction": args.instruction, "task": args.task, "sentences": args.sentences,
            "command": command,
            **({"metric": "return", "max_steps": suite.max_steps} if by_return else {}),
            **({"velocity_window": VELOCITY_WINDOW, "ood_velocity": ood,
                "train_max_velocity": max(suite.goal(t) for t in trained_tasks(ckpt, suite))} if velocity else {}),
        },
        eval_seconds=round(time.time() - started, 1),
    )
    return results


def variant(ckpt: Checkpoint) -> str:
    """How the checkpoint was grounded: "none", or e.g. "contrastive (weight 0.1, temperature 0.1)"."""
    args = ckpt.config.get("train_args", {})
    kind = args.get("grounding", "none")
    if kind == "none":
        return "none"
    settings = f"weight {args.get('ground_weight')}"
    if kind == "contrastive":
        settings += f", temperature {args.get('temperature')}"
    return f"{kind} ({settings})"


def report_quantities(ckpt: Checkpoint, sentence: str) -> None:
    """For a checkpoint that reads numbers: what it read from a free-form sentence (a malformed or
    conflicting number is an error), and a warning for a number missing or beyond training."""
    slots = ckpt.quantity_slots
    if not slots:
        return
    values = ckpt.quantities(sentence)
    print(f"{PROG}: quantities read: {describe(values, slots)}", file=sys.stderr, flush=True)
    for note in reading_notes(values, slots):
        warn(PROG, note)


@dataclass
class Job:
    """One (level, task) cell of the evaluation: its sentences, their embeddings and the budget."""

    level: str
    task: str
    texts: list[str]
    embeddings: np.ndarray
    episodes: int
    seed: int
    checkpoint: str
    suite: str
    split: str = "test"  # whose goal variations: "test", or "val" (suites that define it)
    precision: str = "f32"
    c_policy: PolicyFactory | None = None  # the C backend (--backend c); None: torch
    goal: float | None = None  # locomotion goal outside the task set (the OOD instruction's env)
    instructed: float | None = None  # cheetah-vel: the velocity the sentences ask for
    extrapolation: bool = False  # out-of-distribution cell: reported apart, not in the means
    progress: bool = False  # a progress bar over the cell's episodes (on a terminal)


@lru_cache(maxsize=2)
def _checkpoint(path: str) -> Checkpoint:
    return load_checkpoint(path)


def run_job(job: Job) -> dict:
    """Roll out one cell: sentence e mod n and variation e mod n_variations of the split for episode e."""
    ckpt = _checkpoint(job.checkpoint)
    suite = get_suite(job.suite)
    thetas = ckpt.instantiate(job.embeddings, job.texts)
    n = len(job.texts)
    torch_policies = [TorchPolicy(ckpt.spec, th, ckpt.obs_mean, ckpt.obs_std) for th in thetas]
    max_delta = {"torch": 0.0, "reference": 0.0}
    if job.c_policy is not None:
        c_policies = [job.c_policy(ckpt, emb, sentence=text, precision=job.precision)
                      for emb, text in zip(job.embeddings, job.texts)]
        policies = (_compared(c_policies[e % n], torch_policies[e % n].act, max_delta) for e in range(job.episodes))
    else:
        policies = (torch_policies[e % n].act for e in range(job.episodes))
    # a bar inside the task on a terminal (inline evaluation only: workers would share the line)
    policies = tqdm(policies, total=job.episodes, desc=f"{PROG} [{job.level}] {job.task}", unit="ep", leave=False,
                    disable=None if job.progress else True, file=sys.stderr)
    episodes = run_episodes(suite, job.task, policies, seed=job.seed, split=job.split, goal=job.goal,
                            **suite.rollout_options())
    detail = suite.summarize(episodes, job.task, job.instructed)
    if job.c_policy is not None:
        detail["max_abs_action_delta_c_vs_torch"] = max_delta["torch"]
        detail["max_abs_action_delta_c_vs_reference"] = max_delta["reference"]
    return detail


def _map(fn, jobs: list, workers: int, threads: int):
    """Run jobs in order, inline or on a pool of spawned worker processes (one torch thread each)."""
    if workers <= 1 or len(jobs) <= 1:
        yield from map(fn, jobs)
        return
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_init_worker,
                                      initargs=(os.getpid(), threads)) as pool:
        yield from pool.imap(fn, jobs)


def _init_worker(parent_pid: int, threads: int) -> None:
    die_with_parent(parent_pid)
    limit_threads(threads)


def _map_ray(jobs: list[Job], threads: int, address: str, ckpt: Checkpoint):
    """`run_job` over the jobs in order, as Ray tasks of `threads` cores each (ray_backend.LOCAL or a
    cluster's address): the same numbers as inline or on the pool (each job carries its seeds)."""
    with ray_backend.session(address):
        blob = ray_backend.put(ckpt.path.read_bytes())  # once, for nodes that lack the file
        yield from ray_backend.ordered(_ray_job, [(job, threads, ckpt.sha256, blob) for job in jobs], num_cpus=threads)


def _ray_job(job: Job, threads: int, sha256: str, checkpoint: bytes) -> dict:
    """Ray side of `run_job`: the driver's checkpoint file where this node has it, else its bytes
    (shipped once per evaluation) stored in this node's cache under their SHA-256."""
    limit_threads(threads)
    path = Path(job.checkpoint)
    try:
        here = path.is_file() and _checkpoint(str(path)).sha256 == sha256
    except TenetError:  # another file, not a checkpoint, at that path on this node
        here = False
    if not here:
        path = cache_dir() / "checkpoints" / f"{sha256}.safetensors"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, checkpoint, "checkpoint copy")
    return run_job(replace(job, checkpoint=str(path)))


def _compared(c_policy, torch_policy: Policy, max_delta: dict) -> Policy:
    """The C policy acts; PyTorch and the reference of the C arithmetic (float64 numpy for f32,
    the bit-exact numpy int8 kernel for int8) see the same observation and the gaps are recorded."""

    def act(obs: np.ndarray) -> np.ndarray:
        action = c_policy(obs)
        max_delta["torch"] = max(max_delta["torch"], float(np.max(np.abs(torch_policy(obs) - action))))
        ref = np.asarray(c_policy.reference(obs), dtype=np.float64)
        max_delta["reference"] = max(max_delta["reference"], float(np.max(np.abs(ref - action))))
        return action

    return act


def print_table(results: dict) -> None:
    if "sentences" in results:
        print_sentence_table(results)
        return
    if results.get("metric") == "return":
        print_return_table(results)
        return
    levels = list(results["levels"])
    tasks = list(next(iter(results["levels"].values()))["per_task"])
    width = max(12, *(len(t) for t in tasks))
    print(f"{'task':<{width}s} " + " ".join(f"{lvl:>7s}" for lvl in levels))
    for t in tasks:
        print(f"{t:<{width}s} " + " ".join(f"{results['levels'][lvl]['per_task'][t]:7.2f}" for lvl in levels))
    print(f"{'mean':<{width}s} " + " ".join(f"{results['levels'][lvl]['mean_success']:7.3f}" for lvl in levels))


def print_sentence_table(results: dict) -> None:
    """A row per sentence of a `--sentences` set: its score, the task of the nearest training
    description (what the policy was generated nearest to) and the sentence."""
    rows = results["sentences"]
    by_return = results.get("metric") == "return"
    width = max(12, *(len(r["task"]) for r in rows))
    near_width = max(12, *(len(r["nearest_task"]) for r in rows))
    print(f"{'task':<{width}s} {'return' if by_return else 'success':>8s} {'nearest task':<{near_width}s} cosine  sentence")
    for r in rows:
        mark = " " if r["nearest_task"] == r["task"] else "*"
        print(f"{r['task']:<{width}s} {r['score']:8.2f} {r['nearest_task']:<{near_width}s}{mark}{r['nearest_cosine']:6.3f}  "
              f"{r['sentence']}")
    level = results["levels"][SENTENCES]
    mean = level["mean_return"] if by_return else level["mean_success"]
    right = sum(r["nearest_task"] == r["task"] for r in rows)
    print(f"{'mean':<{width}s} {mean:8.3f}  over {len(rows)} sentences; nearest training description of the "
          f"right task for {right} ({results['settings']['episodes']} episodes per sentence; * another task's)")


def print_return_table(results: dict) -> None:
    """One block per level: return mean +- std per task; for cheetah-vel the achieved velocity too."""
    n = results["settings"]["episodes"]
    for name, level in results["levels"].items():
        rows = [(t, d, "") for t, d in level["detail"].items()]
        rows += [(t, d, " *") for t, d in level.get("extrapolation", {}).items()]
        velocity = "instructed_velocity" in rows[0][1]
        heading = "instructed_heading" in rows[0][1]
        width = max(12, *(len(t) + len(mark) for t, _, mark in rows))
        head = f"[{name}] {'task':<{width}s} {'return (mean +- std)':>22s}"
        if velocity:
            head += f" {'instructed':>10s} {'achieved v (m/s)':>18s} {'|err|':>7s}"
        if heading:
            head += f" {'heading |err| (deg)':>20s}"
        print(head)
        for task, d, mark in rows:
            line = f"{'':{len(name) + 2}s} {task + mark:<{width}s} {d['mean_return']:12.1f} +- {d['std_return']:6.1f}"
            if velocity:
                line += (f" {d['instructed_velocity']:10.3f} {d['achieved_velocity_mean']:9.3f} +- "
                         f"{d['achieved_velocity_std']:5.3f} {d['velocity_abs_error']:7.3f}")
            if heading:
                line += f" {d['heading_abs_error']:20.1f}"
            print(line)
        mean = f"{'':{len(name) + 2}s} {'mean':<{width}s} {level['mean_return']:12.1f}"
        if velocity:
            mean += f"{'':{10 + 30}s}{level['mean_velocity_abs_error']:7.3f}"
        if heading:  # under the rows' "+- std" (10 characters), then the column
            mean += f"{'':10s} {level['mean_heading_abs_error']:20.1f}"
        print(mean)
    if any("extrapolation" in lv for lv in results["levels"].values()):
        print("* out-of-distribution instruction (beyond the training range): not in the means")
    print(f"({n} episodes per task; return over {results['settings'].get('max_steps', '?')} steps"
          + (f"; achieved v = mean forward velocity over the last {VELOCITY_WINDOW} steps"
             if "mean_velocity_abs_error" in results else "")
          + ("; heading |err| = angle between the torso's displacement and the instructed heading"
             if "mean_heading_abs_error" in results else "") + ")")


def write_json(path: str, results: dict) -> None:
    write_atomic(path, (json.dumps(results, indent=2, sort_keys=True) + "\n").encode(), "JSON file")
