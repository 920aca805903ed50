"""tenet-baseline: train and evaluate the paper's baselines (DT, Prompt-DT S/M/L, Prompt-DT-HN) on
our datasets and by our evaluation protocol (tenet/baselines/).

    tenet-baseline train --method prompt-dt --size s --suite mt10 --out runs/pdt-s.safetensors
    tenet-baseline eval --checkpoint runs/pdt-s.safetensors --episodes 50 --json pdt-s.json

Options are dataclasses (tenet/baselines/options.py), checked before any data is read.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from tenet.baselines.evaluate import evaluate_baseline, print_table
from tenet.baselines.options import PROG, BaselineEvalArgs, BaselineTrainConfig, check_eval, check_train
from tenet.baselines.train import train_baseline
from tenet.cli import keep_freed_memory, limit_threads, run_main
from tenet.cli.options import add_options, from_namespace
from tenet.errors import TenetError
from tenet.paths import write_atomic

COMMANDS = {
    "train": (BaselineTrainConfig, "fit a baseline to tenet-train's expert demonstrations"),
    "eval": (BaselineEvalArgs, "roll a baseline out on the test split (tenet-eval's protocol)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="DT, Prompt-DT and Prompt-DT-HN baselines.",
                                     epilog=f"{PROG} COMMAND --help shows the options of one command")
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND")
    for name, (cls, summary) in COMMANDS.items():
        add_options(sub.add_parser(name, help=summary, description=summary), cls, show_defaults=True)
    return parser


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    namespace = parser.parse_args(argv)
    if namespace.command is None:
        sys.stderr.write(parser.format_help())
        raise TenetError(f"give a command: {' or '.join(COMMANDS)} (e.g. {PROG} train --method prompt-dt)")
    args = from_namespace(COMMANDS[namespace.command][0], namespace)
    command = f"{PROG} " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    if isinstance(args, BaselineTrainConfig):
        check_train(args)
        limit_threads(args.threads)
        keep_freed_memory()
        train_baseline(args, command)
        return 0
    check_eval(args)
    results = evaluate_baseline(args, command)
    print_table(results)
    if args.json:
        write_atomic(args.json, (json.dumps(results, indent=2, sort_keys=True) + "\n").encode(), "JSON file")
        print(f"{PROG}: wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
