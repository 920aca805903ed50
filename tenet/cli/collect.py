"""tenet-collect: collect (or reuse) expert demonstrations for a suite into a local Minari dataset.

    tenet-collect --suite mt10 --episodes 40 --dart 0.0 --seed 0 --workers 2 [--tasks a,b]
    tenet-collect --suite cheetah-vel            # the suite's defaults: 20 episodes, DART 0.2
    tenet-collect --suite ant-dir --expert ppo   # the heading-frame PPO expert instead of MPPI
    tenet-collect --suite mt50 --ray [ADDRESS]   # shards as Ray tasks: a local Ray, or a cluster's head

Episodes and DART noise default to the suite's (Meta-World 40 / 0.0, locomotion 20 / 0.2). The
summary reports expert success per task, or mean return per task for return-only suites.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tenet import ray_backend
from tenet.cli import run_main, warn
from tenet.cli.options import option, parse
from tenet.data.collect import collect, repeat_warning
from tenet.data.store import Demos, read_dataset
from tenet.suites import SUITE_NAMES, get_suite

PROG = "tenet-collect"


@dataclass
class CollectArgs:
    suite: str = option("mt10", f"one of {', '.join(SUITE_NAMES)} (default mt10); ml1-pick-place:N for N sampled goals "
                                "(10 % held out, N 10..10000)")
    episodes: int | None = option(None, "episodes per task (default: the suite's, 40 Meta-World, 20 locomotion)")
    dart: float | None = option(None, "std of the Gaussian noise added to executed actions; labels stay clean "
                                      "(default: the suite's, 0 Meta-World, 0.2 locomotion)")
    seed: int = option(0, "noise seed (default 0)")
    workers: int = option(2, "processes, one task per job (default 2; not used with --ray)")
    tasks: str | None = option(None, "comma-separated task subset (default: the suite's training tasks)")
    expert: str = option("", "demonstrator: the suite's own by default (Meta-World scripted, locomotion MPPI); "
                             "ant-dir and cheetah-vel also take 'ppo' (the shipped PPO expert) or a PPO expert file")
    no_progress: bool = option(False, "no progress bar", action="store_true")
    ray: str | None = option(None, ray_backend.HELP + "; the shards are the same bytes as the pool's",
                             nargs="?", const=ray_backend.LOCAL, metavar="ADDRESS")


def _main(argv: list[str] | None) -> int:
    args = parse(CollectArgs, argv, PROG, __doc__.splitlines()[0])
    suite = get_suite(args.suite)
    tasks = None
    if args.tasks is not None:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
        for t in tasks:
            suite.check_task(t)
    episodes, dart = suite.collection(args.episodes, args.dart)
    repeats = repeat_warning(suite, episodes, dart, tasks)
    if repeats:
        warn(PROG, repeats)
    t0 = time.perf_counter()
    did = collect(suite, episodes, dart, args.seed, tasks, workers=args.workers,
                  progress=not args.no_progress, expert=args.expert, ray=args.ray)
    seconds = time.perf_counter() - t0
    demos = read_dataset(did, suite, only_success=False)
    if suite.metric == "return":
        _report_returns(did, demos, suite.max_steps, seconds)
        return 0
    ok = read_dataset(did, suite, only_success=True)
    n_eps = len(np.unique(demos.episode_index))
    n_ok = len(np.unique(ok.episode_index))
    print(f"dataset {did}")
    print(f"episodes {n_eps} ({n_ok} successful), steps {len(demos)} ({len(ok)} in successful episodes), "
          f"{seconds:.1f} s")
    print(f"expert success (ever within {suite.max_steps} steps), mean "
          f"{np.mean(list(demos.success_rate.values())):.3f}:")
    width = max(len(t) for t in demos.success_rate)
    for task, rate in demos.success_rate.items():
        print(f"  {task:<{width}}  {rate:.3f}")
    return 0


def _report_returns(did: str, demos: Demos, max_steps: int, seconds: float) -> None:
    """Return-only suites: every episode is kept; the expert's quality is its mean return."""
    n_eps = len(np.unique(demos.episode_index))
    print(f"dataset {did}")
    print(f"episodes {n_eps} (all kept: return-only suite), steps {len(demos)}, {seconds:.1f} s")
    print(f"expert mean return ({max_steps}-step episodes), mean "
          f"{np.mean(list(demos.mean_return.values())):.1f}:")
    width = max(len(t) for t in demos.mean_return)
    for task, ret in demos.mean_return.items():
        print(f"  {task:<{width}}  {ret:.1f}")


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
