"""Process settings for the small models here: torch threads and glibc's handling of freed memory."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

import torch


def limit_threads(threads: int = 1) -> None:
    """One torch thread per process: measured faster for these small models on 2 cores."""
    torch.set_num_threads(threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed heap memory instead of returning it to the kernel.

    A training step allocates and frees the same ~25 MB of activations; by default glibc hands
    them back (munmap / heap trim) and the next step faults them in again, page by page, which
    costs a sixth of the CPU time per MT10 step.  Returns False where mallopt is unavailable (not
    glibc), which changes nothing else."""
    name = ctypes.util.find_library("c")
    if not name or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(name)
        m_trim_threshold, m_mmap_threshold = -1, -3
        return bool(libc.mallopt(m_trim_threshold, 1 << 30)) and bool(libc.mallopt(m_mmap_threshold, 1 << 30))
    except (OSError, AttributeError):
        return False
