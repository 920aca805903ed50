"""Shipped checkpoints (package data), each beside the command and the evaluation that made it."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from tenet.errors import TenetError

SHIPPED = ("mt50", "ml1-pick-place", "cheetah-vel", "cheetah-dir", "ant-dir")  # each <name>.safetensors beside this file
DEFAULT = "mt50"


def default_checkpoint_path(name: str = DEFAULT) -> Path:
    """Path of a shipped checkpoint; a clear error if this install does not carry it."""
    if name not in SHIPPED:
        raise TenetError(f"unknown shipped checkpoint '{name}' (known: {', '.join(SHIPPED)})")
    path = Path(str(resources.files(__name__) / f"{name}.safetensors"))
    if not path.is_file():
        raise TenetError(f"the shipped checkpoint '{name}' is not in this install ({path} is missing)")
    return path
