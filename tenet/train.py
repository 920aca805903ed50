"""Direct TeNet training: behaviour cloning of expert demos through a text-conditioned hypernetwork.

Reads top to bottom: config, data (demos + description embeddings), model, loop, save. Each step
samples a few tasks, one training (L0) description per task, and a batch of that task's demo
states; the hypernetwork generates each task's policy once and the Gaussian NLL of the expert
label under that policy is minimised. The deterministic mean action is what gets deployed.

Locomotion can add policy-guided rounds (`--guided-rounds`, tenet/guided.py): the fitted policies
steer the MPPI expert that collects the next dataset, and a fresh model is fitted to the latest
rounds' data; each round's checkpoint is kept beside the final one (`<out>.round<k>`).
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import shlex
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from tenet.errors import TenetError

PROG = "tenet-train"


@dataclass
class TrainArgs:
    suite: str = "mt10"
    """benchmark suite (mt10, mt50, ml1-pick-place, cheetah-vel, cheetah-dir, ant-dir)"""
    encoder: str = "minilm"
    """frozen text encoder: 'minilm' (shipped) or a local Hugging Face model directory"""
    pooling: str | None = None
    """mean (default) or last (decoder-only encoders)"""
    tasks: str = ""
    """comma-separated subset of the suite's training tasks (default: all)"""
    steps: int = 20000
    """optimiser steps"""
    seed: int = 0
    """training seed (initialisation, batches); deterministic for a given seed"""
    out: str = ""
    """checkpoint path (default runs/<suite>-s<seed>.safetensors)"""
    episodes: int | None = None
    """expert demonstrations per task (default: the suite's; Meta-World keeps the successful ones)"""
    dart: float | None = None
    """DART noise std on executed actions during collection, labels stay clean (default: the suite's)"""
    expert: str = ""
    """demonstrator: '' = the suite's own (Meta-World scripted, locomotion MPPI); ant-dir also takes
    'ppo' (the shipped heading-frame PPO expert, tenet/experts/ppo.py) or a PPO expert file"""
    data_seed: int = 0
    """seed of the demo collection (kept apart from the training seed so seeds share data)"""
    tasks_per_step: int = 10
    """tasks per optimiser step (all tasks when the suite has fewer)"""
    batch_per_task: int = 256
    """demo states per task per step"""
    lr: float = 1e-3
    """peak AdamW learning rate (cosine decay to 1% after a short warm-up)"""
    weight_decay: float = 0.0
    """AdamW decoupled weight decay on every hypernetwork parameter"""
    hidden: str = "256,128"
    """hidden sizes of the generated MLP: 39-256-128-4 = 43,652 parameters on Meta-World"""
    cond_dim: int = 64
    """width of the projected text embedding g(z) (the head is cond_dim x params)"""
    head_dtype: str = "float32"
    """storage of the head: float32, or float16 (half the checkpoint bytes: cond_dim 128 in the
    MT50 budget); the head is rounded to it before the final save, so the file is what was scored"""
    beta_nll: float = 0.0
    """beta-NLL weight (Seitzer et al. 2022): each term times stop-grad(sigma^(2 beta)); 0 = plain
    Gaussian NLL. A learned sigma lets hard tasks inflate it and fade from the gradient; beta > 0
    counters that (MT50 run of Dec 2026: hammer-v3 stayed at MSE 0.19 with plain NLL)."""
    text_noise: float = 0.0
    """std of Gaussian noise added to the unit text embedding during training (paraphrase robustness)"""
    eval_every: int = 5000
    """steps between quick held-out evaluations (0 = off)"""
    eval_episodes: int = 2
    """episodes per task in a quick evaluation"""
    guided_rounds: int = 0
    """policy-guided rounds (locomotion): collect with MPPI steered by the last policy, refit, repeat
    (tenet/guided.py); 0 = plain behaviour cloning of the expert demos"""
    guided_episodes: int = 8
    """episodes per task collected in each guided round"""
    guided_keep: int = 3
    """each guided round fits the data of this many latest guided rounds"""
    guided_steps: int = 0
    """optimiser steps of each guided round's fit (0 = --steps); guided labels are a function of the
    state, so longer fits help there (Ant-Dir, Dec 2026) where they hurt on plain MPPI labels"""
    guided_from: str = ""
    """steer the first guided round with this checkpoint (shipped name or path) instead of fitting
    round 0 to the plain demos: continues an earlier guided run with other round settings"""
    guided_iterations: int = 1
    """planner iterations per guided step on top of the policy's rollout: a larger improvement per
    round at proportional collection cost (the guided datasets' names record it when not 1)"""
    rotate: bool = False
    """Ant-Dir: fit every task on all training states rotated about the vertical into its heading
    (the ant's dynamics and reward are yaw-invariant; tenet/symmetry.py): tasks x the data"""
    threads: int = 1
    """torch threads (one is fastest for these sizes on 2 cores)"""
    workers: int = 2
    """processes for demo collection"""
    progress: bool = True
    """show progress bars"""


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each dataclass field (CleanRL-style), for --help."""
    docs: dict[str, str] = {}
    body = ast.parse(inspect.getsource(cls)).body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value)
    return docs


def parse_args(argv: list[str] | None) -> TrainArgs:
    parser = argparse.ArgumentParser(prog=PROG, description="Train Direct TeNet by behaviour cloning.")
    docs = field_docs(TrainArgs)
    for f in fields(TrainArgs):
        flag = "--" + f.name.replace("_", "-")
        doc = docs.get(f.name, "").replace("%", "%%")  # argparse formats help strings with %
        doc += f" (default: {f.default})" if f.default not in ("", None) else ""
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=doc)
        else:
            kind = {"int": int, "float": float}.get(str(f.type).removesuffix(" | None"), str)
            parser.add_argument(flag, type=kind, default=f.default, help=doc)
    return TrainArgs(**vars(parser.parse_args(argv)))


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


def train(args: TrainArgs, command: str) -> Path:
    """Plain behaviour cloning, or R policy-guided rounds after it (each a fresh fit)."""
    from tenet.cli import keep_freed_memory, limit_threads
    from tenet.data import load_demos
    from tenet.hypernet import HEAD_DTYPES
    from tenet.suites import get_suite
    from tenet.text import load_encoder

    # ---- config -------------------------------------------------------------------------------
    suite = get_suite(args.suite)
    episodes = suite.default_episodes if args.episodes is None else args.episodes
    dart = suite.default_dart if args.dart is None else args.dart
    if args.steps <= 0 or episodes <= 0 or args.batch_per_task <= 0 or args.tasks_per_step <= 0:
        raise TenetError("--steps, --episodes, --batch-per-task and --tasks-per-step must be positive")
    if (args.guided_rounds < 0 or args.guided_episodes <= 0 or args.guided_keep <= 0 or args.guided_steps < 0
            or args.guided_iterations <= 0):
        raise TenetError("--guided-rounds and --guided-steps must be >= 0, --guided-episodes, --guided-keep and "
                         "--guided-iterations positive")
    if args.guided_rounds and suite.expert_name != "mppi":
        raise TenetError(f"--guided-rounds needs a planning expert (locomotion suites), not {suite.name}")
    suite.expert_tag(args.expert)  # an expert the suite does not offer fails before any collection
    if args.rotate:
        from tenet.symmetry import check_yaw_symmetric

        check_yaw_symmetric(suite)
    if args.head_dtype not in HEAD_DTYPES:
        raise TenetError(f"--head-dtype must be one of {', '.join(HEAD_DTYPES)} (got {args.head_dtype!r})")
    limit_threads(args.threads)
    keep_freed_memory()  # ~10% less CPU per step: no page faults re-mapping the same activations

    # ---- data: demos and description embeddings ----------------------------------------------
    tasks = list(suite.train_tasks)
    if args.tasks:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
        for t in tasks:
            suite.check_task(t)
    out = Path(args.out or f"runs/{suite.name}-s{args.seed}.safetensors")
    if not args.out:
        out.parent.mkdir(parents=True, exist_ok=True)
    if not out.parent.is_dir():
        raise TenetError(f"output directory '{out.parent}' does not exist")
    if args.guided_from and not args.guided_rounds:
        raise TenetError("--guided-from needs --guided-rounds (it only steers guided rounds)")
    encoder = load_encoder(args.encoder, args.pooling)
    if args.guided_from:
        from tenet.checkpoint import resolve_checkpoint

        checkpoint = resolve_checkpoint(args.guided_from)
    else:
        demos = load_demos(suite, episodes, dart_sigma=dart, seed=args.data_seed, tasks=tasks,
                           workers=args.workers, progress=args.progress, expert=args.expert)
        if not args.guided_rounds:
            return fit(args, command, suite, tasks, encoder, demos, out)
        checkpoint = fit(args, command, suite, tasks, encoder, demos, round_path(out, 0))
    from tenet.data import concat_demos
    from tenet.guided import guide_from_checkpoint

    rounds: list = []
    round_args = replace(args, steps=args.guided_steps or args.steps)
    for k in range(1, args.guided_rounds + 1):
        guide = guide_from_checkpoint(checkpoint, suite, tasks, encoder, args.guided_iterations)
        print(f"{PROG}: guided round {k}/{args.guided_rounds}: collecting with MPPI steered by "
              f"{checkpoint} (guide {guide.tag})", flush=True)
        rounds.append(load_demos(suite, args.guided_episodes, dart_sigma=dart, seed=args.data_seed + k,
                                 tasks=tasks, workers=args.workers, progress=args.progress, guide=guide))
        kept = rounds[-args.guided_keep:]
        info = {"guided_round": k, "guide": guide.tag, "datasets": [d.dataset_id for d in kept]}
        if args.guided_from:
            info["guided_from"] = args.guided_from
        checkpoint = fit(round_args, command, suite, tasks, encoder, concat_demos(kept),
                         out if k == args.guided_rounds else round_path(out, k), info)
    return checkpoint


def round_path(out: Path, k: int) -> Path:
    """Where guided round k's checkpoint goes, beside the final one."""
    return out.with_name(f"{out.stem}.round{k}{out.suffix}")


def fit(args: TrainArgs, command: str, suite, tasks: list[str], encoder, demos, out: Path,
        round_info: dict | None = None) -> Path:
    """Fit a fresh hypernetwork to `demos` and save it: model, loop, save."""
    import torch

    from tenet.checkpoint import save_checkpoint
    from tenet.hypernet import HyperConfig, TeNet
    from tenet.policy import PolicySpec, batched_forward

    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    source_states = len(demos)
    if args.rotate:
        from tenet.symmetry import augment_by_rotation

        demos = augment_by_rotation(demos, suite, tasks)
    rows_of_task = [np.flatnonzero(demos.task_index == demos.task_names.index(t)) for t in tasks]
    empty = [t for t, rows in zip(tasks, rows_of_task) if len(rows) == 0]
    if empty:
        raise TenetError(f"no successful expert demonstration for {', '.join(empty[:5])}")
    obs_mean, obs_std = observation_normaliser(demos.obs)
    obs_t = torch.from_numpy((demos.obs - obs_mean) / obs_std).float()
    label_t = torch.from_numpy(np.clip(demos.label, -1.0, 1.0)).float()

    train_texts, train_text_tasks = [], []
    for t in tasks:
        for text in suite.descriptions(t, "l0"):
            train_texts.append(text)
            train_text_tasks.append(t)
    train_embeddings = encoder.embed(train_texts, prog=PROG)
    texts_of_task = [np.array([i for i, tt in enumerate(train_text_tasks) if tt == t]) for t in tasks]
    emb_t = torch.from_numpy(train_embeddings)

    # ---- model --------------------------------------------------------------------------------
    spec = PolicySpec(obs_dim=suite.obs_dim, act_dim=suite.act_dim, hidden=parse_hidden(args.hidden))
    model = TeNet(spec, HyperConfig(embed_dim=encoder.dim, cond_dim=args.cond_dim, head_dtype=args.head_dtype))
    optim = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    print(
        f"{PROG}: suite {suite.name}, {len(tasks)} tasks, {len(demos.obs)} demo states, "
        f"{len(train_texts)} training descriptions, encoder {encoder.id} ({encoder.dim}-d)",
        flush=True,
    )
    print(
        f"{PROG}: generated policy {spec.describe()}: {spec.param_count} parameters, "
        f"{4 * spec.param_count} bytes float32; hypernetwork {model.generator_param_count()} parameters",
        flush=True,
    )

    # ---- loop ---------------------------------------------------------------------------------
    from tqdm import tqdm

    tasks_per_step = min(args.tasks_per_step, len(tasks))
    history: list[dict] = []
    started = time.time()
    bar = tqdm(range(args.steps), desc=PROG, disable=not args.progress, mininterval=2.0, file=sys.stderr)
    running = None
    for step in bar:
        for group in optim.param_groups:
            group["lr"] = lr_at(step, args.steps, args.lr)
        chosen = rng.choice(len(tasks), size=tasks_per_step, replace=False)
        text_rows = np.array([rng.choice(texts_of_task[k]) for k in chosen])
        sample_rows = np.stack([rng.choice(rows_of_task[k], size=args.batch_per_task) for k in chosen])
        z = emb_t[text_rows]  # (T, d)
        if args.text_noise > 0:
            z = z + args.text_noise * torch.randn(z.shape)
        x = obs_t[sample_rows]  # (T, B, obs_dim)
        y = label_t[sample_rows]  # (T, B, act_dim)
        theta, log_std = model(z)  # (T, P), (T, act_dim)
        mean = batched_forward(spec, theta, x)  # (T, B, act_dim)
        inv_var = torch.exp(-2.0 * log_std).unsqueeze(1)  # (T, 1, act_dim)
        nll = 0.5 * (y - mean).pow(2) * inv_var + log_std.unsqueeze(1) + 0.5 * math.log(2 * math.pi)
        if args.beta_nll > 0:
            nll = nll * torch.exp(2.0 * args.beta_nll * log_std).detach().unsqueeze(1)
        loss = nll.mean()
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        mse = (y - mean).pow(2).mean().item()
        running = loss.item() if running is None else 0.98 * running + 0.02 * loss.item()
        if step % 50 == 0:
            bar.set_postfix({"loss/nll": f"{running:.3f}", "loss/mse": f"{mse:.4f}"})
        if step % 500 == 0 or step == args.steps - 1:
            history.append({"step": step, "loss/nll": round(running, 5), "loss/mse": round(mse, 6)})
        if args.eval_every and (step + 1) % args.eval_every == 0 and step + 1 < args.steps:
            quick = quick_eval(model, suite, encoder, obs_mean, obs_std, args.eval_episodes, args.seed, tasks)
            history[-1][f"eval/{suite.metric}"] = quick
            tqdm.write(f"{PROG}: step {step + 1}: held-out {suite.metric} {quick:.3f} (l0_test, "
                       f"{args.eval_episodes} ep/task)", file=sys.stderr)
    bar.close()
    train_seconds = time.time() - started
    model.round_head_to_storage()

    # ---- save ---------------------------------------------------------------------------------
    metrics = {"train_seconds": round(train_seconds, 1), "final_nll": history[-1]["loss/nll"],
               "final_mse": history[-1]["loss/mse"], "history": history,
               "expert_success": demos.success_rate, "expert_return": demos.mean_return,
               "demo_states": int(len(demos.obs)), "source_states": int(source_states)}
    if round_info:
        metrics.update(round_info)
    save_checkpoint(
        out, model, suite=suite.name, encoder=encoder.id, pooling=encoder.pooling,
        obs_mean=obs_mean, obs_std=obs_std, train_texts=train_texts, train_text_tasks=train_text_tasks,
        train_embeddings=train_embeddings, command=command, metrics=metrics,
        extra={"train_args": asdict(args), "task_names": tasks},
    )
    print(f"{PROG}: trained {args.steps} steps in {train_seconds:.0f} s, final NLL {running:.4f}; wrote {out}")
    return out


def quick_eval(model, suite, encoder, obs_mean, obs_std, episodes: int, seed: int, model_tasks: list[str]) -> float:
    """Mean success (or return, by the suite's metric) over held-out L0 sentences and test
    variations, a few episodes per task."""
    import torch

    from tenet.evaluate import run_episodes
    from tenet.policy import TorchPolicy

    was_training = model.training
    model.eval()
    rates = []
    tasks = [t for t in suite.test_tasks if t in set(model_tasks)] or list(suite.test_tasks)
    for task in tasks:
        texts = suite.descriptions(task, "l0_test")
        with torch.no_grad():
            theta, _ = model(torch.from_numpy(encoder.embed(texts, prog=PROG)))
        policies = [TorchPolicy(model.spec, th, obs_mean, obs_std) for th in theta.numpy()]
        results = run_episodes(suite, task, [policies[e % len(policies)].act for e in range(episodes)], seed=seed)
        rates.append(np.mean([r[suite.metric] for r in results]))
    model.train(was_training)
    return float(np.mean(rates))


def main(argv: list[str] | None = None) -> None:
    from tenet.cli import run_main

    def body(argv: list[str] | None) -> int:
        args = parse_args(argv)
        command = "tenet-train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
        train(args, command)
        return 0

    run_main(body, PROG, argv)


if __name__ == "__main__":
    main()
