"""Where TeNet keeps caches (datasets, embeddings, compiled policies): one root, overridable."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """$TENET_CACHE, else ~/.cache/tenet; created on first use."""
    root = Path(os.environ.get("TENET_CACHE") or Path.home() / ".cache" / "tenet")
    root.mkdir(parents=True, exist_ok=True)
    return root
