"""What grounding adds to one training step, measured on the real modules (docs/results).

    python -m tenet.recipes.grounding_cost --suite ant-dir --cond-dim 16 --quantity-dim 9

One training step as `tenet-train` runs it (tasks x states through the generated policies, Gaussian
NLL, backward, AdamW), with and without each grounding variant, on synthetic data of the suite's
sizes. The variants run in interleaved blocks and each keeps its fastest block, so load from other
processes (which only ever slows a block down) affects the ratio far less than timing whole runs
one after another does.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from tenet.cli import run_main
from tenet.grounding import EpisodeIndex, GroundingHead, GroundingOptions, grounding_loss, sample_windows
from tenet.hypernet import HyperConfig, TeNet
from tenet.policy import PolicySpec, batched_forward
from tenet.runtime import limit_threads
from tenet.suites import get_suite

PROG = "python -m tenet.recipes.grounding_cost"


def _step_fn(suite, args, variant: str, windows: int, width: int, layers: int):
    """A closure running one training step of `variant` ("none", "mse", "contrastive") with an encoder
    of `width` and `layers` seeing `windows` windows per task."""
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    n_tasks, episodes, length = 40, 20, suite.max_steps
    spec = PolicySpec(obs_dim=suite.obs_dim, act_dim=suite.act_dim, hidden=(256, 128))
    model = TeNet(spec, HyperConfig(embed_dim=384, cond_dim=args.cond_dim, quantity_dim=args.quantity_dim))
    obs = torch.randn(n_tasks * episodes * length, suite.obs_dim)
    label = torch.rand(len(obs), suite.act_dim) * 2 - 1
    rows = np.arange(len(obs)).reshape(n_tasks, -1)
    emb = torch.randn(n_tasks, 384)
    q = torch.randn(n_tasks, args.quantity_dim)
    options = GroundingOptions(grounding=variant, ground_windows=windows, ground_width=width, ground_layers=layers)
    params = list(model.parameters())
    head = index = None
    if variant != "none":
        head = GroundingHead(suite.obs_dim, suite.act_dim, args.cond_dim, options)
        params += list(head.parameters())
        index = EpisodeIndex.from_arrays(np.repeat(np.arange(n_tasks), episodes * length),
                                         np.tile(np.repeat(np.arange(episodes), length), n_tasks),
                                         list(range(n_tasks)), [str(k) for k in range(n_tasks)])
    optim = torch.optim.AdamW(params, lr=1e-4, foreach=True)  # as tenet.train.fit

    def step() -> None:
        chosen = rng.choice(n_tasks, size=args.tasks_per_step, replace=False)
        sample = np.stack([rng.choice(rows[k], size=args.batch_per_task) for k in chosen])
        c = model.condition(emb[chosen], q[chosen] if args.quantity_dim else None)
        theta, log_std = model.generate(c)
        mean = batched_forward(spec, theta, obs[sample])
        y = label[sample]
        nll = 0.5 * (y - mean).pow(2) * torch.exp(-2.0 * log_std).unsqueeze(1) + log_std.unsqueeze(1)
        loss = nll.mean() + 0.5 * math.log(2 * math.pi)
        if head is not None:
            w = sample_windows(index, obs, label, chosen, options.ground_windows, options.ground_window, rng)
            c_pos = model.condition(emb[chosen], q[chosen] if args.quantity_dim else None) \
                if variant == "contrastive" else None
            ground, _ = grounding_loss(options, c, head.encode(w), w.owner, c_pos)
            loss = loss + ground
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()

    return step


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="ant-dir")
    parser.add_argument("--cond-dim", type=int, default=16)
    parser.add_argument("--quantity-dim", type=int, default=9)
    parser.add_argument("--tasks-per-step", type=int, default=10)
    parser.add_argument("--batch-per-task", type=int, default=256)
    parser.add_argument("--windows", type=int, nargs="+", default=[4], help="trajectory windows per task to time")
    parser.add_argument("--widths", type=int, nargs="+", default=[64], help="encoder widths to time")
    parser.add_argument("--layers", type=int, nargs="+", default=[2], help="encoder layer counts to time")
    parser.add_argument("--block", type=int, default=25, help="steps per timed block")
    parser.add_argument("--rounds", type=int, default=8, help="interleaved blocks per variant")
    args = parser.parse_args(argv)
    limit_threads(1)
    suite = get_suite(args.suite)
    variants = [("none", 0, 0, 0)] + [(v, k, w, n) for k in args.windows for w in args.widths for n in args.layers
                                      for v in ("mse", "contrastive")]
    steps = {key: _step_fn(suite, args, *key) for key in variants}
    for fn in steps.values():  # warm-up
        for _ in range(5):
            fn()
    best = {key: float("inf") for key in variants}
    for _ in range(args.rounds):
        for key, fn in steps.items():
            start = time.perf_counter()
            for _ in range(args.block):
                fn()
            best[key] = min(best[key], (time.perf_counter() - start) / args.block)
    base = best[("none", 0, 0, 0)]
    print(f"{suite.name}: {args.tasks_per_step} tasks x {args.batch_per_task} states per step, cond_dim "
          f"{args.cond_dim}; fastest of {args.rounds} blocks of {args.block} steps, one thread")
    print("| grounding | windows per task | encoder width | layers | ms per step | added |")
    print("|---|---|---|---|---|---|")
    for (variant, k, width, layers), seconds in best.items():
        added = "–" if variant == "none" else f"{100 * (seconds / base - 1):+.0f}%"
        print(f"| {variant} | {k or '–'} | {width or '–'} | {layers or '–'} | {1000 * seconds:.1f} | {added} |")
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
