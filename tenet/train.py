"""Direct TeNet training: behaviour cloning of expert demos through a text-conditioned hypernetwork.

Reads top to bottom: config, data (demos + description embeddings), model, loop, save. Each step
samples a few tasks, one training (L0) description per task, and a batch of that task's demo
states; the hypernetwork generates each task's policy once and the Gaussian NLL of the expert
label under that policy is minimised. The deterministic mean action is what gets deployed.

Two options against run-to-run swing: `--ema` keeps a Polyak average of the hypernetwork's weights,
which is what the quick evaluations score and what the checkpoint holds (the raw weights are not
saved); `--task-loss-norm running` puts every task's mean-action error in units of its own running
RMSE (TaskLossScale), so no task's gradient dominates the shared generator.

Variants that reuse `fit` live in tenet/recipes/: policy-guided rounds (guided.py) and Ant-Dir's
heading rotation (rotation.py); `tenet-train` (tenet/cli/train.py) picks them from its flags.

Under torchrun (tenet/distributed.py) each rank runs the hypernetwork whole and the policies of its
share of the step's tasks; the gathered gradients give every rank the single-process step.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from tenet import distributed
from tenet.checkpoint import save_checkpoint
from tenet.cli import warn
from tenet.cli.options import option
from tenet.data.collect import load_demos, repeat_warning
from tenet.data.naming import suite_slug
from tenet.data.store import Demos
from tenet.errors import TenetError
from tenet.evaluate import run_episodes
from tenet.experts import expert_tag
from tenet.grounding import (
    EpisodeIndex,
    GroundingHead,
    GroundingOptions,
    encoder_layers,
    grounding_loss,
    sample_windows,
)
from tenet.hypernet import HEAD_DTYPES, HEAD_FORMS, HyperConfig, TeNet
from tenet.paths import check_output_path
from tenet.policy import PolicySpec, TorchPolicy, batched_forward
from tenet.quantities import QuantitySlot, feature_dim, fitted_slots, sentence_features, spec_to_dict
from tenet.suites import SUITE_NAMES, Suite, get_suite, suite_class
from tenet.text import TextEncoder, load_encoder

PROG = "tenet-train"


@dataclass
class TrainConfig:
    """Plain behaviour cloning; `tenet-train` adds the recipes' options (recipes/guided.py, rotation.py)."""

    suite: str = option("mt10", "benchmark suite (mt10, mt50, ml1-pick-place, cheetah-vel, cheetah-dir, ant-dir); "
                                "ml1-pick-place:N for N sampled goals, 10 % held out (N 10..10000; 50 = the plain suite)")
    encoder: str = option("minilm", "frozen text encoder: 'minilm' (shipped) or a local Hugging Face model directory")
    pooling: str | None = option(None, "mean (default) or last (decoder-only encoders)")
    tasks: str = option("", "comma-separated subset of the suite's training tasks (default: all)")
    steps: int = option(20000, "optimiser steps")
    seed: int = option(0, "training seed (initialisation, batches); deterministic for a given seed")
    out: str = option("", "checkpoint path (default runs/<suite>-s<seed>.safetensors)")
    episodes: int | None = option(None, "expert demonstrations per task (default: the suite's; Meta-World keeps the "
                                        "successful ones)")
    dart: float | None = option(None, "DART noise std on executed actions during collection, labels stay clean "
                                      "(default: the suite's)")
    expert: str = option("", "demonstrator: '' = the suite's own (Meta-World scripted, locomotion MPPI); ant-dir and "
                             "cheetah-vel also take 'ppo' (the shipped goal-conditioned PPO expert, tenet/experts/ppo.py) "
                             "or a PPO expert file")
    data_seed: int = option(0, "seed of the demo collection (kept apart from the training seed so seeds share data)")
    tasks_per_step: int = option(10, "tasks per optimiser step (all tasks when the suite has fewer)")
    batch_per_task: int = option(256, "demo states per task per step")
    lr: float = option(1e-3, "peak AdamW learning rate (cosine decay to 1% after a short warm-up)")
    weight_decay: float = option(0.0, "AdamW decoupled weight decay on every hypernetwork parameter")
    hidden: str = option("256,128", "hidden sizes of the generated MLP: 39-256-128-4 = 43,652 parameters on "
                                    "Meta-World")
    cond_dim: int = option(64, "width of the projected text embedding g(z) (the head is cond_dim x params)")
    head_dtype: str = option("float32", "storage of the head: float32, or float16 (half the checkpoint bytes: "
                                        "cond_dim 128 in the MT50 budget); the head is rounded to it before the final "
                                        "save, so the file is what was scored")
    head: str = option("dense", "form of the weight-generating head (tenet/hypernet.py): dense (cond_dim x params), "
                                "lowrank (per layer U(c) V(c) of rank --head-rank) or chunked (a shared generator on "
                                "learned chunk embeddings, von Oswald et al. 2020)", choices=HEAD_FORMS)
    head_rank: int = option(HyperConfig.head_rank, "lowrank: rank of each generated layer's offset (cond_dim 64, "
                                                   "rank 16: 3.1 MB float32 for 39-256-128-4)")
    head_chunk: int = option(HyperConfig.head_chunk, "chunked: parameters generated per chunk (the last is truncated)")
    chunk_embed_dim: int = option(HyperConfig.chunk_embed_dim, "chunked: width of each learned chunk embedding")
    head_hidden: int = option(HyperConfig.head_hidden, "chunked: hidden width of the shared chunk generator")
    ema: float = option(0.0, "Polyak (EMA) decay of the hypernetwork's weights, e.g. 0.999; the average is what the "
                             "quick evaluations score and what the checkpoint holds. 0 = off (raw weights saved)")
    task_loss_norm: str = option("none", "running: each task's mean-action error in units of its own running RMSE "
                                         "(no task dominates the shared gradient; replaces --beta-nll); none: plain "
                                         "NLL", choices=("none", "running"))
    beta_nll: float = option(0.0, "beta-NLL weight (Seitzer et al. 2022): each term times stop-grad(sigma^(2 beta)); "
                                  "0 = plain Gaussian NLL. A learned sigma lets hard tasks inflate it and fade from "
                                  "the gradient; beta > 0 counters that")
    text_noise: float = option(0.0, "std of Gaussian noise added to the unit text embedding during training "
                                    "(paraphrase robustness)")
    quantities: str = option("off", "on: read the quantities of each sentence (speed, heading, goal position, "
                                    "direction; tenet/quantities.py) and feed them beside the embedding into g; "
                                    "off: the text embedding alone", choices=("off", "on"))
    eval_every: int = option(5000, "steps between quick evaluations (MT10/MT50: val goals, training sentences; 0 = off)")
    eval_episodes: int = option(2, "episodes per task in a quick evaluation")
    threads: int = option(1, "torch threads (one is fastest for these sizes on 2 cores)")
    device: str = option("cpu", "cpu, or cuda (refused where torch sees no GPU); under torchrun cpu uses gloo, cuda "
                                "nccl with one GPU per process", choices=("cpu", "cuda"))
    workers: int = option(2, "processes for demo collection")
    progress: bool = option(True, "show progress bars")


Augment = Callable[[Demos, Suite, list[str]], Demos]
"""A transform of the demos before a fit (recipes/rotation.py); the checkpoint records both sizes."""


def parse_hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError as exc:
        raise TenetError(f"--hidden must be comma-separated integers, got '{text}'") from exc
    if not sizes or min(sizes) <= 0:
        raise TenetError(f"--hidden must be positive integers, got '{text}'")
    return sizes


def observation_normaliser(obs: np.ndarray, floor: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of the training states. Dimensions that barely move (hidden goal,
    absent second object) get std 1 so that deployment noise in them is not amplified."""
    mean = obs.mean(0, dtype=np.float64)
    std = obs.std(0, dtype=np.float64)
    std = np.where(std < floor, 1.0, std)
    return mean.astype(np.float32), std.astype(np.float32)


def lr_at(step: int, total: int, peak: float, warmup: int = 500) -> float:
    """Linear warm-up (500 steps, or a tenth of a short run), then cosine decay to 1% of the peak."""
    warmup = min(warmup, max(1, total // 10))
    if step < warmup:
        return peak * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return peak * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))


def check_config(config: TrainConfig) -> Suite:
    """Refuse a bad configuration before any data is collected; -> the suite."""
    suite = get_suite(config.suite)
    episodes, _ = suite.collection(config.episodes, config.dart)
    if config.steps <= 0 or episodes <= 0 or config.batch_per_task <= 0 or config.tasks_per_step <= 0:
        raise TenetError("--steps, --episodes, --batch-per-task and --tasks-per-step must be positive")
    if config.cond_dim <= 0 or config.threads <= 0 or config.workers <= 0 or config.eval_episodes <= 0:
        raise TenetError("--cond-dim, --threads, --workers and --eval-episodes must be positive")
    if not (math.isfinite(config.lr) and config.lr > 0):
        raise TenetError(f"--lr must be a positive number (got {config.lr})")
    for flag, value in (("--weight-decay", config.weight_decay), ("--beta-nll", config.beta_nll),
                        ("--text-noise", config.text_noise), ("--eval-every", config.eval_every)):
        if not (math.isfinite(value) and value >= 0):
            raise TenetError(f"{flag} must be >= 0 (got {value})")
    parse_hidden(config.hidden)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise TenetError(f"--device cuda: torch {torch.__version__} sees no CUDA GPU here (use --device cpu)")
    if config.device not in ("cpu", "cuda"):
        raise TenetError(f"--device must be cpu or cuda (got {config.device!r})")
    if config.quantities == "on" and not suite.quantity_slots:
        with_numbers = [name for name in SUITE_NAMES if suite_class(name).quantity_slots]
        raise TenetError(f"--quantities on: the sentences of {suite.name} carry no quantities "
                         f"(suites with quantities: {', '.join(with_numbers)})")
    expert_tag(suite, config.expert)  # an expert the suite does not offer fails before any collection
    if config.head_dtype not in HEAD_DTYPES:
        raise TenetError(f"--head-dtype must be one of {', '.join(HEAD_DTYPES)} (got {config.head_dtype!r})")
    if config.head not in HEAD_FORMS:
        raise TenetError(f"--head must be one of {', '.join(HEAD_FORMS)} (got {config.head!r})")
    if min(config.head_rank, config.head_chunk, config.chunk_embed_dim, config.head_hidden) <= 0:
        raise TenetError("--head-rank, --head-chunk, --chunk-embed-dim and --head-hidden must be positive")
    if not (math.isfinite(config.ema) and 0.0 <= config.ema < 1.0):
        raise TenetError(f"--ema must be a decay in [0, 1), e.g. 0.999, or 0 for off (got {config.ema})")
    if config.task_loss_norm not in ("none", "running"):
        raise TenetError(f"--task-loss-norm must be none or running (got {config.task_loss_norm!r})")
    if config.task_loss_norm == "running" and config.beta_nll > 0:
        raise TenetError("--task-loss-norm running and --beta-nll both reweight the tasks' errors: choose one")
    return suite


def hyper_config(args: TrainConfig, embed_dim: int, quantity_dim: int) -> HyperConfig:
    """The hypernetwork's sizes from the training options."""
    return HyperConfig(embed_dim=embed_dim, cond_dim=args.cond_dim, head_dtype=args.head_dtype,
                       quantity_dim=quantity_dim, head=args.head, head_rank=args.head_rank, head_chunk=args.head_chunk,
                       chunk_embed_dim=args.chunk_embed_dim, head_hidden=args.head_hidden)


class Polyak:
    """An exponential moving average of a model's weights (Polyak averaging), kept in a copy.

    decay_t = min(decay, (1 + t) / (10 + t)) after update t (TensorFlow's ExponentialMovingAverage
    with num_updates): early on the average follows the raw weights instead of remembering the random
    init for ~1 / (1 - decay) steps, which would make the first quick evaluations meaningless."""

    def __init__(self, model: TeNet, decay: float):
        self.decay, self.updates = decay, 0
        self.model = copy.deepcopy(model).requires_grad_(False)

    @torch.no_grad()
    def update(self, model: TeNet) -> None:
        self.updates += 1
        decay = min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))
        for avg, raw in zip(self.model.parameters(), model.parameters()):
            avg.lerp_(raw, 1.0 - decay)  # avg = decay * avg + (1 - decay) * raw


class TaskLossScale:
    """Per-task running loss scale for `--task-loss-norm running`.

    Why: under the Gaussian NLL the mean action of task k gets the gradient (mu - y) / sigma_k^2,
    and sigma_k^2 tracks the task's MSE, so its size is ~1 / RMSE_k: tasks already imitated well pull
    hardest on the shared generator and the hard ones fade (beta-NLL's diagnosis; its one global beta
    trades this off for all tasks at once). Here the mean-action term of task k is its squared error
    divided by r_k * r_mean, r_k = sqrt(EMA of the task's detached batch MSE), r_mean the mean of the
    r_k: the gradient becomes (mu - y) / (r_k r_mean), every task's error in units of its own running
    RMSE, O(1) whatever the task's difficulty, and equal to the NLL's at r_k = sigma_k = r_mean. It
    is a running estimate, not the learned sigma, so the model cannot shrink a task's weight by
    inflating its sigma; sigma is still fitted by the NLL with the mean detached (it is not deployed)."""

    def __init__(self, n_tasks: int, decay: float = 0.99, floor: float = 1e-3):
        self.decay, self.floor = decay, floor  # floor: an RMSE below 1e-3 action units is not a scale
        self.mse = np.full(n_tasks, np.nan)

    def update(self, chosen: np.ndarray, batch_mse: np.ndarray) -> None:
        for k, m in zip(chosen, batch_mse):
            self.mse[k] = m if np.isnan(self.mse[k]) else self.decay * self.mse[k] + (1.0 - self.decay) * m

    def rmse(self) -> np.ndarray:
        """(n_tasks,) running RMSE, NaN for a task not yet drawn."""
        return np.maximum(np.sqrt(self.mse), self.floor)

    def weights(self, chosen: np.ndarray) -> torch.Tensor:
        """1 / (r_k r_mean) for the chosen tasks (T,): the factor on each task's squared error."""
        r = self.rmse()
        return torch.as_tensor(1.0 / (r[chosen] * np.nanmean(r)), dtype=torch.float32)


def run_tasks(config: TrainConfig, suite: Suite) -> list[str]:
    """The run's tasks: --tasks, validated, or the suite's training tasks."""
    tasks = list(suite.train_tasks)
    if config.tasks:
        tasks = [t.strip() for t in config.tasks.split(",") if t.strip()]
        for t in tasks:
            suite.check_task(t)
    return tasks


def plan_run(config: TrainConfig, suite: Suite) -> tuple[list[str], Path]:
    """The run's tasks and checkpoint path (its directory must exist; runs/ is made if defaulted,
    by rank 0 only under torchrun)."""
    tasks = run_tasks(config, suite)
    out = Path(config.out or f"runs/{suite_slug(suite.name)}-s{config.seed}.safetensors")
    if not config.out and distributed.env_rank() == 0:
        out.parent.mkdir(parents=True, exist_ok=True)
    return tasks, check_output_path(out, "--out") if distributed.env_rank() == 0 else out


def plain_demos(config: TrainConfig, suite: Suite, tasks: list[str]) -> Demos:
    """The run's expert demonstrations (collected once, then cached)."""
    episodes, dart = suite.collection(config.episodes, config.dart)
    repeats = repeat_warning(suite, episodes, dart, tasks)
    if repeats and distributed.env_rank() == 0:
        warn(PROG, repeats)
    return load_demos(suite, episodes, dart_sigma=dart, seed=config.data_seed, tasks=tasks, workers=config.workers,
                      progress=config.progress, expert=config.expert)


def train(config: TrainConfig, command: str, augment: Augment | None = None,
          recipe_args: dict[str, Any] | None = None, grounding: GroundingOptions | None = None) -> Path:
    """Plain behaviour cloning: config -> data -> model -> loop -> save (one fit)."""
    suite = check_config(config)
    tasks, out = plan_run(config, suite)
    encoder = load_encoder(config.encoder, config.pooling)
    with distributed.rank_zero_first():  # under torchrun: rank 0 collects and caches, the others read
        demos = plain_demos(config, suite, tasks)
        encoder.embed([text for t in tasks for text in suite.descriptions(t, "l0")], prog=PROG)
    return fit(config, command, suite, tasks, encoder, demos, out, augment=augment, recipe_args=recipe_args,
               grounding=grounding)


def fit(args: TrainConfig, command: str, suite: Suite, tasks: list[str], encoder: TextEncoder, demos: Demos,
        out: Path, round_info: dict | None = None, augment: Augment | None = None,
        recipe_args: dict[str, Any] | None = None, grounding: GroundingOptions | None = None) -> Path:
    """Fit a fresh hypernetwork to `demos` and save it: model, loop, save.

    augment: a transform of the demos first; recipe_args: the recipes' options, recorded beside
    `args` in the checkpoint's train_args; grounding: align g(z) with the task's expert trajectories
    (Grounded TeNet, tenet/grounding.py) beside the BC loss."""
    ddp = distributed.current()  # None in a single process; else this rank computes a share of each step
    main_rank = ddp is None or ddp.is_main
    device = torch.device(ddp.device if ddp else args.device)
    torch.manual_seed(args.seed)  # every rank: the same initial weights
    rng = np.random.default_rng(args.seed)  # every rank: the same global batches
    source_states = len(demos)
    if augment is not None:
        demos = augment(demos, suite, tasks)
    rows_of_task = [np.flatnonzero(demos.task_index == demos.task_names.index(t)) for t in tasks]
    empty = [t for t, rows in zip(tasks, rows_of_task) if len(rows) == 0]
    if empty:
        raise TenetError(f"no successful expert demonstration for {', '.join(empty[:5])}")
    obs_mean, obs_std = observation_normaliser(demos.obs)
    obs_t = torch.from_numpy((demos.obs - obs_mean) / obs_std).float().to(device)
    label_t = torch.from_numpy(np.clip(demos.label, -1.0, 1.0)).float().to(device)

    train_texts, train_text_tasks = [], []
    for t in tasks:
        for text in suite.descriptions(t, "l0"):
            train_texts.append(text)
            train_text_tasks.append(t)
    train_embeddings = encoder.embed(train_texts, prog=PROG)
    texts_of_task = [np.array([i for i, tt in enumerate(train_text_tasks) if tt == t]) for t in tasks]
    emb_t = torch.from_numpy(train_embeddings).to(device)
    # the numbers each training sentence names, as features beside its embedding (--quantities on)
    slots = fitted_slots(suite.quantity_slots, train_texts) if args.quantities == "on" else ()
    q_t = torch.from_numpy(sentence_features(train_texts, slots)).to(device)  # (texts, quantity_dim)

    # ---- model --------------------------------------------------------------------------------
    spec = PolicySpec(obs_dim=suite.obs_dim, act_dim=suite.act_dim, hidden=parse_hidden(args.hidden))
    model = TeNet(spec, hyper_config(args, encoder.dim, feature_dim(slots))).to(device)
    params = list(model.parameters())
    ema = Polyak(model, args.ema) if args.ema > 0 else None  # what is evaluated and saved
    loss_scale = TaskLossScale(len(tasks)) if args.task_loss_norm == "running" else None
    grounded = grounding is not None and grounding.grounding != "none"
    if grounded:  # training only: the trajectory encoder is not saved, export never needs it
        episodes_index = EpisodeIndex.build(demos, tasks)
        trajectory_head = GroundingHead(spec.obs_dim, spec.act_dim, args.cond_dim, grounding).to(device)
        ground_rng = np.random.default_rng([args.seed, 1])  # its own stream: BC draws as without grounding
        params += list(trajectory_head.parameters())
        print(f"{PROG}: grounding {grounding.grounding} (weight {grounding.ground_weight:g}, temperature "
              f"{grounding.temperature:g}): trajectory encoder of {encoder_layers(grounding, args.cond_dim)} "
              f"layer(s), {sum(p.numel() for p in trajectory_head.parameters())} parameters, "
              f"{grounding.ground_windows} windows of {grounding.ground_window} steps per task",
              flush=True)
    # foreach: one kernel per step for all tensors instead of a loop over them (the trajectory encoder
    # adds dozens of small ones); the same arithmetic per element, so the same bits as the loop
    optim = torch.optim.AdamW(params, lr=args.lr, weight_decay=args.weight_decay, foreach=True)
    print(
        f"{PROG}: suite {suite.name}, {len(tasks)} tasks, {len(demos.obs)} demo states, "
        f"{len(train_texts)} training descriptions, encoder {encoder.id} ({encoder.dim}-d)"
        + (f"; {ddp.world_size} processes ({'nccl' if device.type == 'cuda' else 'gloo'})" if ddp else ""),
        flush=True,
    )
    if slots:
        print(f"{PROG}: quantities {', '.join(f'{s.name} ({s.unit}, trained {s.low:g}..{s.high:g})' for s in slots)} "
              f"read from each sentence: {feature_dim(slots)} features beside the embedding", flush=True)
    print(
        f"{PROG}: generated policy {spec.describe()}: {spec.param_count} parameters, "
        f"{4 * spec.param_count} bytes float32; hypernetwork {model.generator_param_count()} parameters, "
        f"{args.head} head {model.head_param_count()} parameters ({model.head_bytes()} bytes {args.head_dtype})"
        + (f"; EMA decay {args.ema:g}" if ema else "") + ("; per-task loss normalisation" if loss_scale else ""),
        flush=True,
    )

    # ---- loop ---------------------------------------------------------------------------------
    tasks_per_step = min(args.tasks_per_step, len(tasks))
    history: list[dict] = []
    started = time.time()
    bar = tqdm(range(args.steps), desc=PROG, disable=not (args.progress and main_rank), mininterval=2.0,
               file=sys.stderr)
    # this rank's tasks of each step: all of them in one process, a contiguous block under torchrun
    part = ddp.share(tasks_per_step) if ddp else slice(None)
    elements = tasks_per_step * args.batch_per_task * spec.act_dim  # of the global batch's NLL terms
    running = None
    ground_running: dict[str, float] = {}
    for step in bar:
        for group in optim.param_groups:
            group["lr"] = lr_at(step, args.steps, args.lr)
        chosen = rng.choice(len(tasks), size=tasks_per_step, replace=False)
        text_rows = np.array([rng.choice(texts_of_task[k]) for k in chosen])
        sample_rows = np.stack([rng.choice(rows_of_task[k], size=args.batch_per_task) for k in chosen])
        z = emb_t[text_rows]  # (T, d)
        if args.text_noise > 0:
            z = z + args.text_noise * torch.randn(z.shape).to(device)  # drawn on CPU: the same on every device
        x = obs_t[sample_rows[part]]  # (T', B, obs_dim); T' = T, or this rank's tasks under torchrun
        y = label_t[sample_rows[part]]  # (T', B, act_dim)
        c = model.condition(z, q_t[text_rows] if slots else None)  # (T, cond_dim)
        theta, log_std = model.generate(c)  # (T, P), (T, act_dim)
        if ddp is not None:  # this rank's policies as leaves: their gradients are gathered below
            theta_all, log_std_all = theta, log_std
            theta, log_std = (t[part].detach().requires_grad_() for t in (theta_all, log_std_all))  # (T', .)
        mean = batched_forward(spec, theta, x)  # (T', B, act_dim)
        inv_var = torch.exp(-2.0 * log_std).unsqueeze(1)  # (T, 1, act_dim)
        nll = 0.5 * (y - mean).pow(2) * inv_var + log_std.unsqueeze(1) + 0.5 * math.log(2 * math.pi)
        if args.beta_nll > 0:
            nll = nll * torch.exp(2.0 * args.beta_nll * log_std).detach().unsqueeze(1)
        # what is logged as loss/nll; also the objective unless normalised per task. Under torchrun
        # this rank's share of the global mean: the ranks' shares sum to it
        bc = nll.mean() if ddp is None else nll.sum() / elements
        loss = bc
        if loss_scale is not None:  # single process only (tenet-train refuses it under torchrun)
            sq = (y - mean).pow(2).mean(dim=(1, 2))  # (T,) each task's batch MSE
            loss_scale.update(chosen, sq.detach().cpu().numpy())
            nll_sigma = (0.5 * (y - mean.detach()).pow(2) * inv_var + log_std.unsqueeze(1)).mean()  # fits sigma only
            loss = 0.5 * (sq * loss_scale.weights(chosen).to(device)).mean() + nll_sigma
        if grounded:
            windows = sample_windows(episodes_index, obs_t, label_t, chosen, grounding.ground_windows,
                                     grounding.ground_window, ground_rng)
            c_pos = None
            if grounding.grounding == "contrastive":  # a second description of each task: text-text positives
                pos_rows = np.array([ground_rng.choice(texts_of_task[k]) for k in chosen])
                c_pos = model.condition(emb_t[pos_rows], q_t[pos_rows] if slots else None)
            ground, ground_logs = grounding_loss(grounding, c, trajectory_head.encode(windows), windows.owner, c_pos)
            loss = loss + ground
            for key, value in ground_logs.items():
                ground_running[key] = value if key not in ground_running else 0.98 * ground_running[key] + 0.02 * value
        optim.zero_grad(set_to_none=True)
        if ddp is None:
            loss.backward()
        else:  # d loss / d theta of every task, gathered; then the hypernetwork's backward as in one process
            grads = torch.autograd.grad(bc, [theta, log_std])  # (T', P), (T', act_dim)
            roots, upstream = [theta_all, log_std_all], [ddp.gather_rows(g, part, tasks_per_step) for g in grads]
            if grounded:  # computed whole on every rank: its gradient needs no exchange
                roots.append(ground)
                upstream.append(torch.ones_like(ground))
            torch.autograd.backward(roots, upstream)
        optim.step()
        if ema is not None:
            ema.update(model)
        if ddp is None:
            mse, bc_value = (y - mean).pow(2).mean().item(), bc.item()
        else:  # the global batch's numbers, as one process would log them
            mse, bc_value = ddp.sum(torch.stack([(y - mean).pow(2).sum().detach() / elements, bc.detach()])).tolist()
        running = bc_value if running is None else 0.98 * running + 0.02 * bc_value
        if step % 50 == 0:
            bar.set_postfix({"loss/nll": f"{running:.3f}", "loss/mse": f"{mse:.4f}",
                             **{k: f"{v:.3f}" for k, v in ground_running.items()}})
        if step % 500 == 0 or step == args.steps - 1:
            history.append({"step": step, "loss/nll": round(running, 5), "loss/mse": round(mse, 6),
                            **{k: round(v, 5) for k, v in ground_running.items()}})
        if args.eval_every and (step + 1) % args.eval_every == 0 and step + 1 < args.steps and main_rank:
            quick = quick_eval(ema.model if ema else model, suite, encoder, obs_mean, obs_std, args.eval_episodes,
                               args.seed, tasks, slots)
            split, level = quick_eval_split(suite)
            history[-1][f"eval/{suite.metric}"] = quick
            tqdm.write(f"{PROG}: step {step + 1}: {split} {suite.metric} {quick:.3f} ({level} sentences, "
                       f"{args.eval_episodes} ep/task)", file=sys.stderr)
    bar.close()
    train_seconds = time.time() - started
    final = (ema.model if ema else model).cpu()  # the average, not the raw weights, is what is saved
    final.round_head_to_storage()
    if not main_rank:
        return out  # rank 0 writes the checkpoint

    # ---- save ---------------------------------------------------------------------------------
    metrics = {"train_seconds": round(train_seconds, 1), "final_nll": history[-1]["loss/nll"],
               "final_mse": history[-1]["loss/mse"], "history": history,
               "expert_success": demos.success_rate, "expert_return": demos.mean_return,
               "demo_states": int(len(demos.obs)), "source_states": int(source_states)}
    if loss_scale is not None:
        metrics["task_loss_rmse"] = {t: None if np.isnan(r) else round(float(r), 6)  # None: never drawn
                                     for t, r in zip(tasks, loss_scale.rmse())}
    if round_info:
        metrics.update(round_info)
    save_checkpoint(
        out, final, suite=suite.name, encoder=encoder.id, pooling=encoder.pooling,
        obs_mean=obs_mean, obs_std=obs_std, train_texts=train_texts, train_text_tasks=train_text_tasks,
        train_embeddings=train_embeddings, command=command, metrics=metrics,
        extra={"train_args": {**asdict(args), **(recipe_args or {})}, "task_names": tasks,
               **({"quantities": spec_to_dict(slots)} if slots else {})},
    )
    print(f"{PROG}: trained {args.steps} steps in {train_seconds:.0f} s, final NLL {running:.4f}; wrote {out}")
    return out


def quick_eval_split(suite: Suite) -> tuple[str, str]:
    """(split, description level) of the progress evaluation: the validation variations with the
    training sentences where the suite has them (MT10/MT50), so watching a run never looks at the
    test goals or the held-out sentences; else the test variations and held-out L0 sentences."""
    return ("val", "l0") if "val" in suite.splits else ("test", "l0_test")


def quick_eval(model: TeNet, suite: Suite, encoder: TextEncoder, obs_mean: np.ndarray, obs_std: np.ndarray,
               episodes: int, seed: int, model_tasks: list[str], slots: tuple[QuantitySlot, ...] = ()) -> float:
    """Mean success (or return, by the suite's metric) over quick_eval_split's variations and
    sentences, a few episodes per task."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    rates = []
    tasks = [t for t in suite.test_tasks if t in set(model_tasks)] or list(suite.test_tasks)
    split, level = quick_eval_split(suite)
    for task in tasks:
        texts = suite.descriptions(task, level)
        with torch.no_grad():
            q = torch.from_numpy(sentence_features(texts, slots)).to(device) if slots else None
            theta, _ = model(torch.from_numpy(encoder.embed(texts, prog=PROG)).to(device), q)
        policies = [TorchPolicy(model.spec, th, obs_mean, obs_std) for th in theta.cpu().numpy()]
        results = run_episodes(suite, task, [policies[e % len(policies)].act for e in range(episodes)], seed=seed,
                               split=split)
        rates.append(np.mean([r[suite.metric] for r in results]))
    model.train(was_training)
    return float(np.mean(rates))
