"""tenet-eval: evaluate a checkpoint on held-out goals and sentences (tenet/evaluate.py).

`--backend c` runs the exported C policy: the exporter is looked up here, at the command line, by
name (C_BACKEND), so the training package itself never imports tenet.codegen.
"""

from __future__ import annotations

import importlib
import shlex
import sys

from tenet.cli import run_main
from tenet.cli.options import build_parser, from_namespace
from tenet.errors import TenetError
from tenet.evaluate import PROG, EvalArgs, PolicyFactory, evaluate, print_table, write_json
from tenet.recipes.plot import velocity_plot

C_BACKEND = "tenet.codegen.parity:make_c_policy"
DESCRIPTION = "Evaluate a TeNet checkpoint on held-out goals and sentences."


def c_policy_factory() -> PolicyFactory:
    """The exporter's C backend (checkpoint + embedding -> compiled C policy)."""
    module_name, name = C_BACKEND.split(":")
    try:
        return getattr(importlib.import_module(module_name), name)
    except ImportError as exc:
        raise TenetError(f"--backend c needs tenet.codegen, which this install lacks ({exc})") from None


def _main(argv: list[str] | None) -> int:
    args = from_namespace(EvalArgs, build_parser(EvalArgs, PROG, DESCRIPTION).parse_args(argv))
    command = "tenet-eval " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    results = evaluate(args, command, c_policy_factory() if args.backend == "c" else None)
    print_table(results)
    if args.json:
        write_json(args.json, results)
        print(f"{PROG}: wrote {args.json}")
    if args.plot:
        velocity_plot(results, args.plot)
        print(f"{PROG}: wrote {args.plot}")
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
