"""The three baselines by name: config class, model class, and the label used in tables."""

from __future__ import annotations

from torch import nn

from tenet.baselines import METHODS
from tenet.baselines.dt import DecisionTransformer, DTConfig
from tenet.baselines.prompt_dt import PromptDecisionTransformer
from tenet.baselines.prompt_dt_hn import HNConfig, PromptDTHN
from tenet.errors import TenetError

LABELS = {"dt": "DT", "prompt-dt": "Prompt-DT", "prompt-dt-hn": "Prompt-DT-HN"}


def config_class(method: str) -> type:
    if method not in METHODS:
        raise TenetError(f"unknown baseline method {method!r} (choose from {', '.join(METHODS)})")
    return HNConfig if method == "prompt-dt-hn" else DTConfig


def build(method: str, cfg: DTConfig | HNConfig) -> nn.Module:
    """The (randomly initialised) model of `method` with shapes `cfg`."""
    if not isinstance(cfg, config_class(method)):
        raise TenetError(f"{method} needs a {config_class(method).__name__}")
    if method == "dt":
        if cfg.prompt_len:
            raise TenetError("DT takes no prompt: prompt_steps and prompt_episodes must be 0")
        return DecisionTransformer(cfg)
    if method == "prompt-dt":
        return PromptDecisionTransformer(cfg)
    return PromptDTHN(cfg)


def label(method: str, size: str) -> str:
    """e.g. "Prompt-DT-S", "DT-M", "Prompt-DT-HN", "Prompt-DT (custom)"."""
    if method == "prompt-dt-hn":
        return LABELS[method] + ("" if size == "default" else f" ({size})")
    return LABELS[method] + (f"-{size.upper()}" if size in ("s", "m", "l") else f" ({size})")
