"""Evaluating a baseline by the shared protocol: `tenet.evaluate.run_episodes` on the test split
(or `--split val` on MT10/MT50, for choosing a recipe).

Episode e of a task runs test variation e mod n_variations with seed as tenet-eval's, and (the
prompted methods) prompt e mod the task's prompts. Prompts are training-seed demonstrations of the
task: the checkpoint's prompt bank for a task it was trained on; for a task it never saw (the
meta-learning suites' held-out goals) the expert demonstrations of that task collected with the
checkpoint's own collection settings (train split start states, the training data seed), as
Prompt-DT's few-shot protocol. Never a step of the episode being evaluated.

DT and Prompt-DT act from their full context every step: the last K steps (fewer at the start of
an episode, unpadded: there are no positions to pad for), one forward pass of prompt + context per
step, no cache. The return-to-go starts at the task's target (the best training demonstration's
R_0; for an untrained task the prompts' best, or for DT the mean of the trained tasks' targets)
and drops by each reward the env pays, which `run_episodes` does not hand to a policy: the suite
given to it wraps its env so that each step's reward reaches the episode's policy.
Prompt-DT-HN generates its policy from the prompt once per episode; that MLP then acts alone.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm

from tenet.baselines.checkpoint import Baseline, load_baseline
from tenet.baselines.data import PromptBank, demo_episodes, prompt_bank
from tenet.baselines.options import PROG, BaselineEvalArgs, check_eval
from tenet.errors import TenetError
from tenet.evaluate import FOLLOWED, _map, run_episodes
from tenet.paths import check_output_path
from tenet.policy import TorchPolicy
from tenet.runtime import limit_threads
from tenet.suites import Suite, get_suite


class ContextPolicy:
    """One episode of DT / Prompt-DT: obs -> action from the last K steps (and the prompt)."""

    def __init__(self, baseline: Baseline, target_return: float, prompt: PromptBank | None = None):
        self.model, self.norm, cfg = baseline.model, baseline.norm, baseline.cfg
        self.max_t = cfg.max_ep_len - 1
        self.prompt = None if prompt is None else prompt.tensors(self.norm)  # (1, P, .)
        self.rtg, self.obs, self.act, self.t = (deque(maxlen=cfg.context) for _ in range(4))
        self.next_rtg = float(target_return)
        self.step = 0
        self.act_dim = cfg.act_dim

    def reward(self, r: float) -> None:
        """The env paid r for the last action: the return still to go shrinks by it (DT's rollout)."""
        self.next_rtg -= float(r)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.obs.append(self.norm.obs(np.asarray(obs, dtype=np.float32)))
        self.rtg.append(self.next_rtg)
        self.t.append(min(self.step, self.max_t))
        self.act.append(np.zeros(self.act_dim, np.float32))  # a_t: after s_t, so never attended to
        with torch.inference_mode():
            action = self.model(torch.from_numpy(self.norm.rtg(np.array(self.rtg)))[None],  # (1, T, 1)
                                torch.from_numpy(np.stack(self.obs))[None],  # (1, T, obs_dim)
                                torch.from_numpy(np.stack(self.act))[None],  # (1, T, act_dim)
                                torch.tensor(list(self.t))[None],  # (1, T)
                                None, self.prompt)[0, -1].numpy()
        action = np.clip(np.nan_to_num(action, nan=0.0), -1.0, 1.0).astype(np.float32)
        self.act[-1] = action  # the context holds what was executed
        self.step += 1
        return action


def hn_policy(baseline: Baseline, prompt: PromptBank) -> TorchPolicy:
    """Prompt-DT-HN: the policy its hypernetwork generates from `prompt` (a TeNet policy)."""
    theta = baseline.model.instantiate(prompt.tensors(baseline.norm))[0].numpy()
    return TorchPolicy(baseline.cfg.spec, theta, baseline.norm.obs_mean, baseline.norm.obs_std)


class _RewardTap:
    """An env that hands each step's reward to `listener` (the current episode's policy)."""

    def __init__(self, env):
        self._env = env
        self.listener: Callable[[float], None] | None = None

    def step(self, action):
        out = self._env.step(action)
        if self.listener is not None:
            self.listener(out[1])
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


class _TappedSuite:
    """The suite, whose envs report rewards through a _RewardTap (the last one made is `tap`)."""

    def __init__(self, suite: Suite):
        self._suite = suite
        self.tap: _RewardTap | None = None

    def make_env(self, *args, **kwargs):
        self.tap = _RewardTap(self._suite.make_env(*args, **kwargs))
        return self.tap

    def make_goal_env(self, *args, **kwargs):
        self.tap = _RewardTap(self._suite.make_goal_env(*args, **kwargs))
        return self.tap

    def __getattr__(self, name: str) -> Any:
        return getattr(self._suite, name)


@dataclass
class Job:
    """One task of the evaluation: its prompts (None for DT) and where the return-to-go starts."""

    checkpoint: str
    suite: str
    task: str
    episodes: int
    seed: int
    target_return: float
    prompts: PromptBank | None
    progress: bool = False
    split: str = "test"  # whose goal variations: "test", or "val" (suites that define it)


@lru_cache(maxsize=2)
def _baseline(path: str) -> Baseline:
    return load_baseline(path)


def run_job(job: Job) -> dict:
    baseline = _baseline(job.checkpoint)
    suite = _TappedSuite(get_suite(job.suite))
    n_prompts = 0 if job.prompts is None else len(job.prompts.task)

    def policies():
        for e in range(job.episodes):
            prompt = None if job.prompts is None else job.prompts.select(np.array([e % n_prompts]))
            if baseline.method == "prompt-dt-hn":
                policy = hn_policy(baseline, prompt).act
                suite.tap.listener = None
            else:
                policy = ContextPolicy(baseline, job.target_return, prompt)
                suite.tap.listener = policy.reward
            yield policy

    stream = tqdm(policies(), total=job.episodes, desc=f"{PROG} {job.task}", unit="ep", leave=False,
                  disable=None if job.progress else True, file=sys.stderr)
    episodes = run_episodes(suite, job.task, stream, seed=job.seed, split=job.split, **suite.rollout_options())
    return suite.summarize(episodes, job.task, suite.instructed(job.task))


def task_prompts(baseline: Baseline, suite: Suite, tasks: list[str],
                 progress: bool) -> tuple[dict[str, PromptBank], dict[str, str], dict[str, float]]:
    """Per task: its prompts, where they came from, and (untrained tasks) the best R_0 of the
    demonstrations they were cut from. Collects demos only for tasks the checkpoint never saw."""
    prompts, source, demo_targets = {}, {}, {}
    trained = {t: k for k, t in enumerate(baseline.tasks)}
    for task in tasks:
        if task in trained:
            prompts[task] = baseline.prompts.select(baseline.prompts.of_task(trained[task]))
            source[task] = "checkpoint (training demonstrations)"
    missing = [t for t in tasks if t not in trained]
    if missing:
        args = baseline.config.get("train_args", {})
        ep, info = demo_episodes(suite, missing, args.get("episodes"), args.get("dart"), int(args.get("data_seed", 0)),
                                 str(args.get("expert", "")), int(args.get("workers", 1)), progress)
        cfg = baseline.cfg
        bank = prompt_bank(ep, cfg.prompt_steps, cfg.prompt_episodes, baseline.config["prompt_mode"],
                           int(args.get("prompt_bank", 10)), int(args.get("seed", 0)))
        for k, task in enumerate(missing):
            prompts[task] = bank.select(bank.of_task(k))
            source[task] = f"training-seed demonstrations of the task ({info['dataset_id']})"
            demo_targets[task] = float(ep.initial_returns(k).max())
    return prompts, source, demo_targets


def target_returns(baseline: Baseline, tasks: list[str], demo_targets: dict[str, float]) -> dict[str, float]:
    """Where each task's return-to-go starts: the checkpoint's target for a trained task, else the
    best R_0 of the task's prompt demonstrations, else (DT, no demonstration of the task) the mean
    of the trained tasks' targets."""
    known = baseline.config["target_return"]
    fallback = float(np.mean(list(known.values())))
    return {t: float(known[t]) if t in known else demo_targets.get(t, fallback) for t in tasks}


def evaluate_baseline(args: BaselineEvalArgs, command: str) -> dict:
    check_eval(args)
    if args.json:
        check_output_path(args.json, "--json")
    limit_threads(args.threads)
    baseline = load_baseline(args.checkpoint)
    suite = get_suite(args.suite or baseline.suite)
    if (suite.obs_dim, suite.act_dim) != (baseline.cfg.obs_dim, baseline.cfg.act_dim):
        raise TenetError(f"checkpoint is for {baseline.cfg.obs_dim}-d obs / {baseline.cfg.act_dim}-d actions, "
                         f"suite {suite.name} has {suite.obs_dim} / {suite.act_dim}")
    suite.check_split(args.split)
    tasks = list(suite.test_tasks)
    if args.tasks:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
        for t in tasks:
            suite.check_task(t)
    prompts, sources, demo_targets = ({}, {}, {}) if baseline.prompts is None else task_prompts(
        baseline, suite, tasks, args.progress)
    targets = target_returns(baseline, tasks, demo_targets)
    jobs = [Job(checkpoint=str(baseline.path), suite=suite.name, task=t, episodes=args.episodes, seed=args.seed,
                target_return=targets[t], prompts=prompts.get(t), progress=args.workers == 1 and args.progress,
                split=args.split)
            for t in tasks]
    by_return = suite.metric == "return"
    detail: dict[str, dict] = {}
    started = time.time()
    for job, cell in zip(jobs, _map(run_job, jobs, args.workers, args.threads)):
        detail[job.task] = cell
        line = (f"return {cell['mean_return']:.1f} +- {cell['std_return']:.1f}" if by_return
                else f"success {cell['success']:.2f}")
        print(f"{PROG}: {baseline.label} {job.task:<28s} {line}", file=sys.stderr, flush=True)
    per_task = {t: d["mean_return"] if by_return else d["success"] for t, d in detail.items()}
    results: dict = {"method": baseline.method, "label": baseline.label, "per_task": per_task, "detail": detail}
    if by_return:
        results.update(metric="return", mean_return=float(np.mean(list(per_task.values()))))
        for key in FOLLOWED:
            if all(key in d for d in detail.values()):
                results[f"mean_{key}"] = float(np.mean([d[key] for d in detail.values()]))
    else:
        results.update(metric="success", mean_success=float(np.mean(list(per_task.values()))))
    cfg = baseline.cfg
    results["settings"] = {
        "checkpoint": str(baseline.path), "checkpoint_sha256": baseline.sha256, "suite": suite.name,
        "method": baseline.method, "size": baseline.size, "param_count": baseline.param_count,
        "episodes": args.episodes, "seed": args.seed, "train_seed": baseline.config.get("train_args", {}).get("seed"),
        "split": args.split, "workers": args.workers, "target_return": targets, "command": command,
        **({"context": cfg.context} if baseline.method != "prompt-dt-hn" else {}),
        **({"prompt": {"steps": cfg.prompt_steps, "episodes": cfg.prompt_episodes,
                       "mode": baseline.config["prompt_mode"], "source": sources}} if cfg.prompt_len else {}),
        **({"max_steps": suite.max_steps} if by_return else {}),
    }
    results["eval_seconds"] = round(time.time() - started, 1)
    return results


def print_table(results: dict) -> None:
    by_return = results["metric"] == "return"
    width = max(12, *(len(t) for t in results["per_task"]))
    print(f"{results['label']}: {'return' if by_return else 'success'} per task "
          f"({results['settings']['episodes']} episodes each, {results['settings']['split']} split)")
    for task, value in results["per_task"].items():
        print(f"{task:<{width}s} {value:9.2f}" if by_return else f"{task:<{width}s} {value:7.2f}")
    mean = results["mean_return"] if by_return else results["mean_success"]
    print(f"{'mean':<{width}s} {mean:9.2f}" if by_return else f"{'mean':<{width}s} {mean:7.3f}")
