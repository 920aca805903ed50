"""python -m tenet.cli.ppo: train a suite's goal-conditioned PPO expert (experts/ppo_train.py), or
score an expert file's noise-free returns per split (how the shipped one was chosen).

    python -m tenet.cli.ppo --suite ant-dir --steps 1000000 --seed 2 --out ant-dir-expert.safetensors
    python -m tenet.cli.ppo --suite cheetah-vel --steps 1000000 --out cheetah-vel-expert.safetensors
    python -m tenet.cli.ppo --suite cheetah-dir --steps 1000000 --out cheetah-dir-expert.safetensors
    python -m tenet.cli.ppo --evaluate ppo
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tenet.cli import run_main
from tenet.cli.options import option, parse
from tenet.errors import TenetError
from tenet.experts.ppo import HeadingPolicy, check_expert_fits, load_expert, resolve_ppo_expert, save_expert, suite_frame
from tenet.experts.ppo_train import PPOConfig, evaluate_expert_policy, train_ppo
from tenet.runtime import limit_threads
from tenet.suites import Suite, get_suite

PROG = "python -m tenet.cli.ppo"
_ERRORS = ("velocity_abs_error", "heading_abs_error")  # summary keys reported beside the return
DESCRIPTION = ("PPO expert for Ant-Dir, Cheetah-Vel or Cheetah-Dir: one goal-conditioned policy, trained by RL, "
               "serves every direction or speed.")


@dataclass
class PPOArgs:
    suite: str = option("ant-dir", "ant-dir (heading frame), cheetah-vel (target speed as an input) or "
                                  "cheetah-dir (direction +1/-1 as an input)")
    steps: int = option(PPOConfig.total_steps, "env steps (default 1,000,000)")
    seed: int = option(0, "")
    envs: int = option(PPOConfig.envs, "")
    rollout_steps: int = option(PPOConfig.rollout_steps, "")
    out: str | None = option(None, "the expert file to write (.safetensors)")
    evaluate: str | None = option(None, "instead of training: score an expert file ('ppo' = the shipped one), "
                                        "noise-free, on the training and the held-out tasks", metavar="EXPERT")
    episodes: int = option(3, "episodes per task for --evaluate (default 3)")
    no_progress: bool = option(False, "", action="store_true")


def _main(argv: list[str] | None) -> int:
    args = parse(PPOArgs, argv, PROG, DESCRIPTION)
    limit_threads(1)  # small networks: one thread is faster here
    suite = get_suite(args.suite)
    frame = suite_frame(suite)
    if args.evaluate is not None:
        path = resolve_ppo_expert(suite.name, args.evaluate)
        policy = load_expert(path)
        check_expert_fits(suite, policy, str(path))
        return _report(suite, policy, args.episodes)
    if args.out is None:
        raise TenetError("--out is required to train (or give --evaluate EXPERT)")
    if not Path(args.out).expanduser().resolve().parent.is_dir():
        raise TenetError(f"output directory '{Path(args.out).parent}' does not exist")
    if args.steps < args.envs * args.rollout_steps:
        raise TenetError(f"--steps must be at least --envs x --rollout-steps ({args.envs * args.rollout_steps})")
    config = PPOConfig(total_steps=args.steps, seed=args.seed, envs=args.envs, rollout_steps=args.rollout_steps)
    weights, obs_rms, summary = train_ppo(suite, config, progress=not args.no_progress)
    meta = {"suite": suite.name, "frame": frame, "ppo": asdict(config), "train": summary,
            "command": f"{PROG} " + " ".join(sys.argv[1:] if argv is None else argv)}
    digest = save_expert(args.out, weights, obs_rms.mean, obs_rms.var, meta)
    policy = load_expert(args.out)
    test = [s["mean_return"] for s in evaluate_expert_policy(suite, policy, suite.test_tasks).values()]
    print(f"wrote {args.out} (sha256 {digest[:12]}): {summary['steps']} steps in {summary['seconds']:.0f} s; "
          f"deterministic return on the held-out tasks {np.mean(test):.1f} ({', '.join(f'{v:.0f}' for v in test)})")
    return 0


def _report(suite: Suite, policy: HeadingPolicy, episodes: int) -> int:
    """--evaluate: the expert's noise-free mean return per split (how the shipped one was chosen)."""
    if episodes <= 0:
        raise TenetError("--episodes must be positive")
    print(f"expert sha256 {policy.sha256[:12]}, {episodes} noise-free episodes per task")
    for split, tasks in (("training", suite.train_tasks), ("held-out", suite.test_tasks)):
        summaries = list(evaluate_expert_policy(suite, policy, tasks, episodes).values())
        returns = np.array([s["mean_return"] for s in summaries])
        errors = [f"{key} {np.mean([s[key] for s in summaries]):.3f}" for key in _ERRORS if key in summaries[0]]
        print(f"{split} tasks ({len(tasks)}): mean return {returns.mean():.1f}, min {returns.min():.1f}"
              + (f", {int((returns < 300).sum())} below 300" if policy.frame == "heading" else "")
              + "".join(f", {e}" for e in errors))
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
