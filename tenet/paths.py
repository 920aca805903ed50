"""Where TeNet keeps caches, and how it writes files a user asked for.

One cache root ($TENET_CACHE, else ~/.cache/tenet).  Every output a command writes goes through
`check_output_path` before any work starts, then `atomic_output`: a temporary file beside the
target, renamed over it once complete, so an interrupted run leaves no partial file.  An existing
target must be a regular file (or a symlink, which is replaced, never written through): a FIFO,
a device or a directory is refused, and new files get the mode the user's umask allows.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tenet.errors import TenetError


def cache_dir() -> Path:
    """$TENET_CACHE, else ~/.cache/tenet; created on first use."""
    root = Path(os.environ.get("TENET_CACHE") or Path.home() / ".cache" / "tenet")
    if root.exists() and not root.is_dir():
        raise TenetError(f"the cache directory '{root}' (TENET_CACHE) exists and is not a directory")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TenetError(f"cannot create the cache directory '{root}' (TENET_CACHE): {exc.strerror}") from None
    return root


def check_output_path(path: str | Path, what: str = "output") -> Path:
    """Refuse an output path that cannot be written as a regular file, before any work starts."""
    text = str(path)
    if not text or text.endswith(os.sep) or (os.altsep and text.endswith(os.altsep)):
        raise TenetError(f"{what} '{text}' names a directory, not a file")
    p = Path(path).expanduser()
    if p.is_symlink():
        return p  # the link itself is replaced, never written through
    if p.exists():
        mode = p.stat().st_mode
        if stat.S_ISDIR(mode):
            raise TenetError(f"{what} '{text}' is a directory, not a file")
        if not stat.S_ISREG(mode):
            raise TenetError(f"{what} '{text}' exists and is not a regular file (a device, FIFO or socket): "
                             f"refusing to replace it")
    parent = p.parent
    if not parent.is_dir():
        raise TenetError(f"output directory '{parent}' does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise TenetError(f"output directory '{parent}' is not writable")
    try:  # probe now (root passes os.access everywhere), not after minutes of work
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise TenetError(f"output directory '{parent}' is not writable ({exc.strerror})") from None
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: str | Path, what: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path` in one rename.

    The target is checked again (a FIFO may have appeared since the first check); on any error
    the temporary file is removed and the target is untouched."""
    target = check_output_path(path, what)
    try:
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise TenetError(f"cannot write to '{target.parent}': {exc.strerror}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a new file follows the umask
        check_output_path(target, what)
        os.replace(tmp, target)
    except OSError as exc:
        raise TenetError(f"cannot write '{target}': {exc.strerror}") from None
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | Path, data: bytes, what: str = "output") -> None:
    """Write `data` to `path` through `atomic_output`."""
    with atomic_output(path, what) as tmp:
        tmp.write_bytes(data)
