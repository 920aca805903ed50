"""Evaluation protocol (DESIGN.md 3.4): success ever within the horizon on unseen goal variations.

A policy is instantiated once per sentence; episode e of a task uses sentence e mod n and test
variation e mod n_variations, so every number covers both held-out wording and held-out goals.
Levels: L0 = held-out canonical sentences, L1 = reworded, L2 = longer and indirect paraphrases.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from tenet.errors import TenetError

PROG = "tenet-eval"
LEVELS = {"L0": "l0_test", "L1": "l1", "L2": "l2"}
Policy = Callable[[np.ndarray], np.ndarray]


def run_episode(env, policy: Policy, max_steps: int, seed: int) -> dict:
    """One rollout; stops at the first success, as Meta-World's own evaluation does."""
    obs, _ = env.reset(seed=seed)
    total, success, steps = 0.0, False, 0
    for steps in range(1, max_steps + 1):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if info.get("success", 0.0) >= 1.0:
            success = True
            break
        if terminated or truncated:
            break
    return {"success": success, "steps": steps, "return": total}


def run_episodes(suite, task: str, policies: list[Policy], seed: int = 0, split: str = "test") -> list[dict]:
    """Episode e runs policies[e] on variation e mod n_variations of the split (one env per task)."""
    n_var = suite.n_variations(task, split)
    env = suite.make_env(task, split, 0)
    results = []
    try:
        for e, policy in enumerate(policies):
            env.set_variation(e % n_var)
            results.append(run_episode(env, policy, suite.max_steps, seed=seed * 100_003 + e))
    finally:
        env.close()
    return results


def parse_levels(text: str) -> list[str]:
    levels = [s.strip().upper() for s in text.split(",") if s.strip()]
    bad = [s for s in levels if s not in LEVELS]
    if not levels or bad:
        raise TenetError(f"unknown level '{bad[0] if bad else text}' (choose from {', '.join(LEVELS)})")
    return levels


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Evaluate a TeNet checkpoint on held-out goals and sentences.")
    p.add_argument("--checkpoint", default="mt50", help="shipped name (mt50) or a checkpoint path (default: mt50)")
    p.add_argument("--suite", default=None, help="suite to evaluate on (default: the checkpoint's)")
    p.add_argument("--tasks", default=None, help="comma-separated subset of tasks (default: the suite's test tasks)")
    p.add_argument("--episodes", type=int, default=50, help="rollouts per task and level (default: 50)")
    p.add_argument("--levels", default="L0", help="description levels, e.g. L0,L1,L2 (default: L0)")
    p.add_argument("--instruction", default=None, help="evaluate one free-form sentence (needs --task)")
    p.add_argument("--task", default=None, help="task on which --instruction is evaluated")
    p.add_argument("--encoder", default=None, help="local encoder directory if not where the checkpoint says")
    p.add_argument("--backend", choices=("torch", "c"), default="torch",
                   help="torch, or c: the exported C policy drives the env and torch is compared each step")
    p.add_argument("--precision", choices=("f32", "int8"), default="f32",
                   help="arithmetic of the C policy with --backend c (default: f32)")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed (default: 0)")
    p.add_argument("--json", default=None, help="write results as JSON to this path")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process (default: 1)")
    p.add_argument("--workers", type=int, default=1, help="evaluation processes, one task at a time each (default: 1)")
    return p


def evaluate(args: argparse.Namespace) -> dict:
    from tenet.checkpoint import load_checkpoint
    from tenet.cli import limit_threads
    from tenet.suites import get_suite
    from tenet.text import check_instruction, load_encoder

    if args.episodes <= 0 or args.workers <= 0:
        raise TenetError("--episodes and --workers must be positive")
    if args.precision != "f32" and args.backend != "c":
        raise TenetError("--precision int8 needs --backend c (the torch policy is float32)")
    if (args.instruction is None) != (args.task is None):
        raise TenetError("--instruction and --task go together")
    if args.json:
        out_dir = Path(args.json).expanduser().resolve().parent
        if not out_dir.is_dir():
            raise TenetError(f"output directory '{out_dir}' does not exist")
    limit_threads(args.threads)
    levels = parse_levels(args.levels)
    ckpt = load_checkpoint(args.checkpoint)
    suite = get_suite(args.suite or ckpt.suite)
    if (suite.obs_dim, suite.act_dim) != (ckpt.spec.obs_dim, ckpt.spec.act_dim):
        raise TenetError(f"checkpoint is for {ckpt.spec.obs_dim}-d obs / {ckpt.spec.act_dim}-d actions, "
                         f"suite {suite.name} has {suite.obs_dim} / {suite.act_dim}")
    if args.instruction is not None:
        suite.check_task(args.task)
        tasks = [args.task]
        sentence_sets = {"custom": {args.task: [check_instruction(args.instruction)]}}
    else:
        tasks = list(suite.test_tasks)
        if args.tasks:
            tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
            for t in tasks:
                suite.check_task(t)
        sentence_sets = {lvl: {t: suite.descriptions(t, LEVELS[lvl]) for t in tasks} for lvl in levels}
    encoder = load_encoder(args.encoder or ckpt.encoder, ckpt.pooling)

    jobs = [
        Job(level=level, task=task, texts=per_task[task], embeddings=encoder.embed(per_task[task], prog=PROG),
            episodes=args.episodes, seed=args.seed, backend=args.backend, checkpoint=str(ckpt.path),
            suite=suite.name, precision=args.precision)
        for level, per_task in sentence_sets.items()
        for task in tasks
    ]
    results: dict = {"levels": {lvl: {"per_task": {}, "detail": {}} for lvl in sentence_sets}}
    started = time.time()
    for job, detail in zip(jobs, _map(run_job, jobs, args.workers, args.threads)):
        results["levels"][job.level]["per_task"][job.task] = detail["success"]
        results["levels"][job.level]["detail"][job.task] = detail
        gaps = ""
        if "max_abs_action_delta_c_vs_torch" in detail:
            gaps = (f"  max|C-torch| {detail['max_abs_action_delta_c_vs_torch']:.2e}"
                    f"  max|C-reference| {detail['max_abs_action_delta_c_vs_reference']:.2e}")
        print(f"{PROG}: [{job.level}] {job.task:<28s} success {detail['success']:.2f}{gaps}", file=sys.stderr, flush=True)
    for level in results["levels"].values():
        level["mean_success"] = float(np.mean(list(level["per_task"].values())))
    if args.backend == "c":
        for key in ("max_abs_action_delta_c_vs_torch", "max_abs_action_delta_c_vs_reference"):
            results[key] = max(d[key] for lvl in results["levels"].values() for d in lvl["detail"].values())
    first = next(iter(results["levels"].values()))
    results.update(
        mean_success=first["mean_success"],
        per_task=first["per_task"],
        settings={
            "checkpoint": str(ckpt.path), "checkpoint_sha256": ckpt.sha256, "suite": suite.name,
            "encoder": encoder.id, "levels": list(sentence_sets), "episodes": args.episodes,
            "seed": args.seed, "backend": args.backend, "precision": args.precision, "split": "test",
            "workers": args.workers,
            "instruction": args.instruction, "task": args.task,
            "command": "tenet-eval " + " ".join(shlex.quote(a) for a in args.argv),
        },
        eval_seconds=round(time.time() - started, 1),
    )
    return results


@dataclass
class Job:
    """One (level, task) cell of the evaluation: its sentences, their embeddings and the budget."""

    level: str
    task: str
    texts: list[str]
    embeddings: np.ndarray
    episodes: int
    seed: int
    backend: str
    checkpoint: str
    suite: str
    precision: str = "f32"


@lru_cache(maxsize=2)
def _checkpoint(path: str):
    from tenet.checkpoint import load_checkpoint

    return load_checkpoint(path)


def run_job(job: Job) -> dict:
    """Roll out one cell: sentence e mod n and test variation e mod n_variations for episode e."""
    from tenet.policy import TorchPolicy
    from tenet.suites import get_suite

    ckpt = _checkpoint(job.checkpoint)
    suite = get_suite(job.suite)
    thetas = ckpt.instantiate(job.embeddings)
    n = len(job.texts)
    torch_policies = [TorchPolicy(ckpt.spec, th, ckpt.obs_mean, ckpt.obs_std) for th in thetas]
    max_delta = {"torch": 0.0, "reference": 0.0}
    if job.backend == "c":
        # The only place tenet/ reaches into the exporter: the C backend is the exporter's product.
        from tenet.codegen.cpolicy import make_c_policy

        c_policies = [make_c_policy(ckpt, emb, sentence=text, precision=job.precision)
                      for emb, text in zip(job.embeddings, job.texts)]
        policies = [_compared(c_policies[e % n], torch_policies[e % n].act, max_delta) for e in range(job.episodes)]
    else:
        policies = [torch_policies[e % n].act for e in range(job.episodes)]
    episodes = run_episodes(suite, job.task, policies, seed=job.seed)
    detail = {
        "success": float(np.mean([r["success"] for r in episodes])),
        "mean_steps": float(np.mean([r["steps"] for r in episodes])),
        "mean_return": float(np.mean([r["return"] for r in episodes])),
    }
    if job.backend == "c":
        detail["max_abs_action_delta_c_vs_torch"] = max_delta["torch"]
        detail["max_abs_action_delta_c_vs_reference"] = max_delta["reference"]
    return detail


def _map(fn, jobs: list, workers: int, threads: int):
    """Run jobs in order, inline or on a pool of spawned worker processes (one torch thread each)."""
    if workers <= 1 or len(jobs) <= 1:
        yield from map(fn, jobs)
        return
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(threads,)) as pool:
        yield from pool.imap(fn, jobs)


def _init_worker(threads: int) -> None:
    from tenet.cli import limit_threads

    limit_threads(threads)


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
    levels = list(results["levels"])
    tasks = list(next(iter(results["levels"].values()))["per_task"])
    width = max(12, *(len(t) for t in tasks))
    print(f"{'task':<{width}s} " + " ".join(f"{lvl:>7s}" for lvl in levels))
    for t in tasks:
        print(f"{t:<{width}s} " + " ".join(f"{results['levels'][lvl]['per_task'][t]:7.2f}" for lvl in levels))
    print(f"{'mean':<{width}s} " + " ".join(f"{results['levels'][lvl]['mean_success']:7.3f}" for lvl in levels))


def write_json(path: str, results: dict) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> None:
    from tenet.cli import run_main

    def body(argv: list[str] | None) -> int:
        args = build_parser().parse_args(argv)
        args.argv = sys.argv[1:] if argv is None else argv
        results = evaluate(args)
        print_table(results)
        if args.json:
            write_json(args.json, results)
            print(f"{PROG}: wrote {args.json}")
        return 0

    run_main(body, PROG, argv)


if __name__ == "__main__":
    main()
