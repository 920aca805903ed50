"""python -m tenet.cli.text_probe: how much of a task's number a linear readout finds in the
frozen encoder's embedding (tenet/recipes/text_probe.py)."""

from __future__ import annotations

from dataclasses import dataclass

from tenet.cli import run_main
from tenet.cli.options import option, parse
from tenet.evaluate import parse_levels, write_json
from tenet.recipes.text_probe import PROG, probe, report

DESCRIPTION = "How much of a task's number can be read off the frozen encoder's embedding of a sentence?"


@dataclass
class ProbeArgs:
    suite: str = option("cheetah-vel", "cheetah-vel or ant-dir (default: cheetah-vel)")
    encoder: str = option("minilm", "'minilm' or a local Hugging Face model directory")
    levels: str = option("L0", "held-out description levels, e.g. L0,L1,L2 (default: L0)")
    json: str | None = option(None, "also write the result as JSON to this path")


def _main(argv: list[str] | None) -> int:
    a = parse(ProbeArgs, argv, PROG, DESCRIPTION)
    result = probe(a.suite, a.encoder, parse_levels(a.levels))
    print(report(result))
    if a.json:
        write_json(a.json, result)
        print(f"{PROG}: wrote {a.json}")
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
