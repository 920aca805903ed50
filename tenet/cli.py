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


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed heap memory instead of returning it to the kernel.

    A training step allocates and frees the same ~25 MB of activations; by default glibc hands
    them back (munmap / heap trim) and the next step faults them in again, page by page — about
    6,000 page faults and a sixth of the CPU time per MT10 step, measured. Returns False where
    mallopt is unavailable (not glibc), which changes nothing else."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if not name or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(name)
        m_trim_threshold, m_mmap_threshold = -1, -3
        return bool(libc.mallopt(m_trim_threshold, 1 << 30)) and bool(libc.mallopt(m_mmap_threshold, 1 << 30))
    except (OSError, AttributeError):
        return False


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
