"""`tenet-baseline train` and `tenet-baseline eval` options, and their checks (no torch imported:
a bad command line fails before the heavy modules load)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from tenet.baselines import METHODS, PROMPT_MODES, SIZE_NAMES
from tenet.cli.options import option
from tenet.errors import TenetError

PROG = "tenet-baseline"


@dataclass
class BaselineTrainConfig:
    """tenet-baseline train: fit DT, Prompt-DT or Prompt-DT-HN to the same demos tenet-train uses."""

    method: str = option("prompt-dt", "dt, prompt-dt or prompt-dt-hn", choices=METHODS)
    size: str = option("s", "dt / prompt-dt backbone: s, m or l (tenet/baselines/dt.py: ~1M, ~6M, ~39M parameters "
                            "with Prompt-DT on MT10); prompt-dt-hn has one size (~5M)", choices=SIZE_NAMES)
    n_layer: int = option(0, "transformer layers instead of the size's (0: the size's; prompt-dt-hn: of its prompt "
                             "encoder, 3); makes the size 'custom'")
    n_head: int = option(0, "attention heads instead of the size's (0: the size's)")
    n_embd: int = option(0, "transformer width instead of the size's (0: the size's)")
    suite: str = option("mt10", "benchmark suite (mt10, mt50, ml1-pick-place, cheetah-vel, cheetah-dir, ant-dir)")
    tasks: str = option("", "comma-separated subset of the suite's training tasks (default: all)")
    steps: int = option(20000, "optimiser steps")
    seed: int = option(0, "training seed (initialisation, batches, prompts)")
    out: str = option("", "checkpoint path (default runs/<method>-<size>-<suite>-s<seed>.safetensors)")
    episodes: int | None = option(None, "expert demonstrations per task (default: the suite's, as tenet-train)")
    dart: float | None = option(None, "DART noise of the collection (default: the suite's, as tenet-train)")
    expert: str = option("", "demonstrator, as tenet-train's --expert ('' = the suite's own)")
    data_seed: int = option(0, "seed of the demo collection (the same data as tenet-train --data-seed)")
    tasks_per_step: int = option(10, "tasks per optimiser step (all tasks when the suite has fewer)")
    batch_per_task: int | None = option(None, "per task and step: context windows for dt / prompt-dt (default 16, "
                                              "Prompt-DT's), states for prompt-dt-hn (default 256, tenet-train's)")
    lr: float | None = option(None, "peak AdamW learning rate (default 1e-4 for dt / prompt-dt as Prompt-DT, 1e-3 "
                                    "for prompt-dt-hn as tenet-train); linear warm-up, cosine decay to 1%")
    weight_decay: float = option(1e-4, "AdamW weight decay (DT's 1e-4)")
    warmup: int = option(1000, "warm-up steps (at most a tenth of the run)")
    grad_clip: float = option(0.25, "gradient norm clip (DT's 0.25; 0 = off)")
    context: int = option(20, "K: steps of context (DT and Prompt-DT use 20)")
    prompt_steps: int = option(5, "prompt steps per prompt episode (Prompt-DT's 5)")
    prompt_episodes: int = option(1, "prompt episodes (Prompt-DT's 1)")
    prompt_mode: str = option("last", "which steps of a demonstration: last (Prompt-DT's default) or a random segment",
                              choices=PROMPT_MODES)
    prompt_bank: int = option(10, "prompts per task kept in the checkpoint for evaluation (from the training demos)")
    dropout: float = option(0.1, "dropout in the transformer (DT's 0.1)")
    cond_dim: int = option(96, "prompt-dt-hn: width of g(z); the dense head is cond_dim x policy parameters")
    hidden: str = option("256,128", "prompt-dt-hn: hidden sizes of the generated policy MLP (TeNet's)")
    log_every: int = option(100, "steps between loss records in the checkpoint's history")
    threads: int = option(1, "torch threads")
    device: str = option("cpu", "where the model trains: cpu, or cuda (refused where torch sees no GPU); batches are "
                                "drawn on the CPU either way, and the checkpoint is saved from the CPU",
                         choices=("cpu", "cuda"))
    workers: int = option(2, "processes for demo collection")
    progress: bool = option(True, "show progress bars")


@dataclass
class BaselineEvalArgs:
    """tenet-baseline eval: the shared protocol (tenet.evaluate.run_episodes) on the test (or val) split."""

    checkpoint: str = option("", "a tenet-baseline checkpoint", required=True)
    suite: str | None = option(None, "suite (default: the checkpoint's)")
    tasks: str = option("", "comma-separated subset of the suite's test tasks (default: all)")
    episodes: int = option(50, "rollouts per task (episode e: test variation e mod n, prompt e mod the task's prompts)")
    seed: int = option(0, "evaluation seed")
    split: str = option("test", "goal variations: test, or val (mt10/mt50: for choosing a recipe without the test "
                                "data; default: test)", choices=("test", "val"))
    workers: int = option(1, "processes (one task per job)")
    threads: int = option(1, "torch threads per process")
    json: str | None = option(None, "write all results to this JSON file")
    progress: bool = option(True, "show progress bars (demo collection for untrained tasks)")


def check_train(config: BaselineTrainConfig) -> None:
    """Refuse a bad configuration before any data is collected or torch is imported."""
    if config.method == "prompt-dt-hn" and config.size != "s":
        raise TenetError("prompt-dt-hn comes in one size (~5M: a 3-layer prompt encoder and TeNet's hypernetwork); "
                         "--n-layer / --n-head / --n-embd / --cond-dim change its parts")
    for flag, value in (("--steps", config.steps), ("--tasks-per-step", config.tasks_per_step),
                        ("--context", config.context), ("--prompt-steps", config.prompt_steps),
                        ("--prompt-episodes", config.prompt_episodes), ("--prompt-bank", config.prompt_bank),
                        ("--cond-dim", config.cond_dim), ("--log-every", config.log_every),
                        ("--threads", config.threads), ("--workers", config.workers)):
        if value <= 0:
            raise TenetError(f"{flag} must be positive (got {value})")
    for flag, value in (("--n-layer", config.n_layer), ("--n-head", config.n_head), ("--n-embd", config.n_embd),
                        ("--warmup", config.warmup)):
        if value < 0:
            raise TenetError(f"{flag} must be >= 0 (got {value})")
    if config.batch_per_task is not None and config.batch_per_task <= 0:
        raise TenetError(f"--batch-per-task must be positive (got {config.batch_per_task})")
    if config.episodes is not None and config.episodes <= 0:
        raise TenetError(f"--episodes must be positive (got {config.episodes})")
    if config.lr is not None and not (math.isfinite(config.lr) and config.lr > 0):
        raise TenetError(f"--lr must be a positive number (got {config.lr})")
    for flag, value in (("--weight-decay", config.weight_decay), ("--grad-clip", config.grad_clip)):
        if not (math.isfinite(value) and value >= 0):
            raise TenetError(f"{flag} must be >= 0 (got {value})")
    if not (math.isfinite(config.dropout) and 0.0 <= config.dropout < 1.0):
        raise TenetError(f"--dropout must be in [0, 1) (got {config.dropout})")


def check_eval(args: BaselineEvalArgs) -> None:
    if args.episodes <= 0 or args.workers <= 0 or args.threads <= 0:
        raise TenetError("--episodes, --workers and --threads must be positive")
