"""The command line shared by the recipes that turn `tenet-eval --json` results into a table and a figure."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable, TypeVar

from tenet.paths import check_output_path, write_atomic
from tenet.recipes.plot import check_plot_path

Rows = TypeVar("Rows")


def report_main(argv: list[str] | None, prog: str, description: str, results_help: str,
                read: Callable[[list[Path]], Rows], table: Callable[[Rows], str],
                figure: Callable[[Rows, str], Path]) -> int:
    """RESULTS... [--figure F] [--table T]: every output is checked before any result is read."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("results", nargs="+", help=results_help)
    parser.add_argument("--figure", help="figure to write (.png, .pdf, .svg)")
    parser.add_argument("--table", help="markdown table to write; printed when not given")
    args = parser.parse_args(argv)
    if args.figure:
        check_plot_path(args.figure)
    if args.table:
        check_output_path(Path(args.table), "table")
    rows = read([Path(r) for r in args.results])
    text = table(rows)
    if args.table:
        write_atomic(Path(args.table), text.encode("utf-8"), "table")
    else:
        print(text, end="")
    if args.figure:
        print(f"wrote {figure(rows, args.figure)}")
    return 0
