"""python -m tenet.cli.mppi: one MPPI expert episode at any goal, or the expert's quality on the
held-out tasks (experts/mppi.py).

    python -m tenet.cli.mppi --suite ant-dir --goal 216 [--set warm_iterations=1 ...]
    python -m tenet.cli.mppi --suite cheetah-vel --held-out 3   (expert quality on the test tasks)
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields

import numpy as np

from tenet.cli import run_main
from tenet.cli.options import option, parse
from tenet.errors import TenetError
from tenet.experts.mppi import SUITE_CONFIGS, MPPIConfig, benchmark, held_out_quality

PROG = "python -m tenet.cli.mppi"


@dataclass
class MPPIArgs:
    suite: str = option(required=True, help="", choices=sorted(SUITE_CONFIGS))
    goal: float | None = option(None, "m/s, +1/-1 or degrees (one episode)")
    held_out: int = option(0, "instead: N noise-free episodes on each held-out task (test variations)", metavar="N")
    json: str | None = option(None, "with --held-out: write the table as JSON here")
    steps: int = option(200, "")
    variation: int = option(0, "")
    set: list[str] = option([], "override an MPPIConfig field", action="append", metavar="FIELD=VALUE")


def _main(argv: list[str] | None = None) -> int:
    args = parse(MPPIArgs, argv, PROG, __doc__.split("\n\n")[0])
    kinds = {f.name: type(getattr(MPPIConfig(), f.name)) for f in fields(MPPIConfig)}
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in kinds:
            raise TenetError(f"unknown MPPI setting {key!r} (one of {', '.join(kinds)})")
        overrides[key] = kinds[key](value)
    if (args.goal is None) == (args.held_out <= 0):
        raise TenetError("give either --goal G (one episode) or --held-out N (episodes per held-out task)")
    if args.held_out > 0:
        table = held_out_quality(args.suite, args.held_out, args.steps, **overrides)
        for task, r in table.items():
            print(f"{args.suite} {task}: return {r['mean_return']:.1f} +- {r['std_return']:.1f}, achieved velocity "
                  f"(x, last 20) {r['achieved_velocity']:.3f}, falls {r['falls']}, {r['cpu_seconds_per_episode']:.1f} CPU-s/ep")
        mean = float(np.mean([r["mean_return"] for r in table.values()]))
        print(f"{args.suite} held-out mean return {mean:.1f} ({args.held_out} episodes per task, no DART noise)")
        if args.json:
            with open(args.json, "w", encoding="utf-8") as f:
                json.dump({"suite": args.suite, "episodes": args.held_out, "overrides": overrides,
                           "mean_return": mean, "per_task": table}, f, indent=1)
        return 0
    res = benchmark(args.suite, args.goal, args.steps, args.variation, **overrides)
    print(f"{args.suite} goal {args.goal:g} {overrides or 'defaults'}: {res['cpu_seconds']:.1f} CPU-s, "
          f"{res['steps']} steps, return {res['return']:.1f}, achieved velocity (x, last 20) "
          f"{res['achieved_velocity']:.3f}, action jitter {res['action_jitter']:.3f}{', fell' if res['fell'] else ''}")
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
