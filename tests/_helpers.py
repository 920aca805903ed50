"""Small helpers shared by the exporter tests (pytest puts tests/ on sys.path)."""

from __future__ import annotations

import numpy as np


def unit(seed: int, dim: int = 384) -> np.ndarray:
    """A deterministic random unit vector: a stand-in sentence embedding."""
    z = np.random.default_rng(seed).normal(size=dim).astype(np.float32)
    return z / np.linalg.norm(z)
