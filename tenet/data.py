"""Demonstration datasets (placeholder; full module follows)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """Root of every on-disk cache: $TENET_CACHE, else ~/.cache/tenet."""
    root = os.environ.get("TENET_CACHE")
    return Path(root).expanduser() if root else Path.home() / ".cache" / "tenet"
