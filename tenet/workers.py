"""Worker processes that never outlive the command that started them, and the temporary files a
killed command leaves behind.

A pool worker asks the kernel to send it SIGTERM when its parent dies (Linux prctl
PR_SET_PDEATHSIG), so `kill -9` of `tenet-collect` or `tenet-eval` stops its workers too instead
of leaving them at full CPU until their task ends.  Temporary names carry the writer's pid, so the
next run can tell an abandoned temporary (its writer is gone) from one in use.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import re
import shutil
import signal
import sys
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this process when `parent_pid` dies (Linux; elsewhere a no-op)."""
    if sys.platform.startswith("linux"):
        name = ctypes.util.find_library("c")
        if name:
            try:
                ctypes.CDLL(name, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
            except (OSError, AttributeError):
                pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def temporary_prefix(prefix: str) -> str:
    """`prefix` + this process's pid: a temporary name `remove_abandoned` can judge."""
    return f"{prefix}{os.getpid()}-"


def remove_abandoned(folder: Path, prefix: str, unowned_age_s: float = 3600.0) -> list[Path]:
    """Remove `prefix<pid>-*` entries of `folder` whose writer is gone (and `prefix*` entries
    without a pid, from older versions, once they are `unowned_age_s` old); -> what was removed."""
    removed = []
    if not folder.is_dir():
        return removed
    pattern = re.compile(re.escape(prefix) + r"(\d+)-")
    for entry in folder.glob(prefix + "*"):
        match = pattern.match(entry.name)
        if match:
            abandoned = not pid_alive(int(match.group(1)))
        else:
            try:
                abandoned = time.time() - entry.stat().st_mtime > unowned_age_s
            except OSError:
                continue
        if abandoned:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed
