"""The console scripts (one module each) and their shared plumbing: one-line errors, exit code 2,
no tracebacks.  This package's own import stays light: a command checks its arguments before it
imports torch, transformers or MuJoCo."""

from __future__ import annotations

import sys
import unicodedata
from typing import Callable, NoReturn

from tenet.errors import TenetError


def printable(text: str) -> str:
    """`text` safe for a terminal: control, format (bidi overrides) and unpaired-surrogate
    characters become \\x / \\u escapes, so a sentence or a checkpoint's text cannot move the
    cursor, recolour the screen or reorder what follows it."""
    out = []
    for ch in text:
        if ch in "\t" or not (unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp")):
            out.append(ch)
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}")
    return "".join(out)


def undecodable(text: str) -> bool:
    """True if `text` holds bytes that were not UTF-8 (Python keeps them as lone surrogates)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def warn(prog: str, message: str) -> None:
    """Print a one-line warning to stderr (used for truncation, extrapolation, ...)."""
    print(f"{prog}: warning: {printable(message)}", file=sys.stderr, flush=True)


def limit_threads(threads: int = 1) -> None:
    """tenet.runtime.limit_threads, imported here only when called (it imports torch)."""
    from tenet.runtime import limit_threads as limit  # the CLI boundary: torch after the arguments

    limit(threads)


def keep_freed_memory() -> bool:
    """tenet.runtime.keep_freed_memory (imported when called, as limit_threads)."""
    from tenet.runtime import keep_freed_memory as keep  # the CLI boundary: torch after the arguments

    return keep()


def run_main(main: Callable[[list[str] | None], int | None], prog: str, argv: list[str] | None = None) -> NoReturn:
    """Run a CLI body; a TenetError becomes `prog: error: msg` and exit 2, Ctrl-C exit 130."""
    try:
        code = main(argv)
    except TenetError as exc:
        print(f"{prog}: error: {printable(str(exc))}", file=sys.stderr, flush=True)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr, flush=True)
        sys.exit(130)
    sys.exit(int(code or 0))
