"""Shared plumbing for the console scripts: one-line errors, exit code 2, no tracebacks."""

from __future__ import annotations

import os
import sys
from typing import Callable, NoReturn

from tenet.errors import TenetError


def warn(prog: str, message: str) -> None:
    """Print a one-line warning to stderr (used for truncation, extrapolation, ...)."""
    print(f"{prog}: warning: {message}", file=sys.stderr, flush=True)


def limit_threads(threads: int = 1) -> None:
    """One torch thread per process: measured faster for these small models on 2 cores."""
    import torch

    torch.set_num_threads(threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))


def run_main(main: Callable[[list[str] | None], int | None], prog: str, argv: list[str] | None = None) -> NoReturn:
    """Run a CLI body; a TenetError becomes `prog: error: msg` and exit 2, Ctrl-C exit 130."""
    try:
        code = main(argv)
    except TenetError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr, flush=True)
        sys.exit(130)
    sys.exit(int(code or 0))
