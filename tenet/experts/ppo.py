"""PPO expert for Ant-Dir at collection time: one heading-frame policy serves every direction.

Why: TeNet clones whatever expert it is given, and the MPPI planner's actions are a noisy
function of the state (they carry the planner's random draws), so cloned MPPI policies stand
rather than walk (docs/notes).  A policy trained by RL is a smooth function of the state, which is
what behaviour cloning needs.  The ant's dynamics and reward are invariant under a rotation about
the vertical (tenet/suites/locomotion/symmetry.py): the expert for heading theta is the heading-0
expert applied to the observation rotated by -theta, so `PPOExpert(theta)` serves any direction.
The trainer is experts/ppo_train.py (torch); this module is numpy only, so collection workers
never import torch.

The expert file is safetensors (the actor's weights, the observation mean and variance) with a
JSON config in its metadata; loading never unpickles.

    python -m tenet.cli.ppo --suite ant-dir --steps 1000000 --seed 2 --out ant-dir-expert.safetensors
    python -m tenet.cli.ppo --evaluate ppo      # the shipped expert, noise-free, per split
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import load_file, save_file

from tenet.errors import TenetError
from tenet.paths import atomic_output
from tenet.suites.locomotion.symmetry import rotate_ant_observations

FORMAT = "tenet-ppo-expert"
FORMAT_VERSION = 1
_META_KEY = "tenet_ppo_config"
OBS_CLIP = 10.0  # normalised observations are clipped to +-10 (CleanRL's NormalizeObservation wrapper)


def normalise(obs: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    return np.clip((obs - mean) / np.sqrt(var + 1e-8), -OBS_CLIP, OBS_CLIP)


# -- the expert at collection time (numpy) -----------------------------------------------------------

@dataclass(frozen=True)
class HeadingPolicy:
    """The trained actor: heading-frame observation -> mean action (tanh MLP), numpy only."""

    weights: tuple[np.ndarray, ...]  # W0 (h, obs), b0, W1 (h, h), b1, W2 (act, h), b2
    obs_mean: np.ndarray
    obs_var: np.ndarray
    config: dict
    sha256: str

    def __call__(self, heading_obs: np.ndarray) -> np.ndarray:
        x = normalise(np.atleast_2d(heading_obs), self.obs_mean, self.obs_var)
        w0, b0, w1, b1, w2, b2 = self.weights
        x = np.tanh(x @ w0.T + b0)
        x = np.tanh(x @ w1.T + b1)
        return np.clip(x @ w2.T + b2, -1.0, 1.0)


class PPOExpert:
    """Expert for one heading: rotates the observation into the heading frame, then acts."""

    def __init__(self, policy: HeadingPolicy, heading_deg: float):
        self.policy = policy
        self.heading = math.radians(float(heading_deg))

    def act(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        frame = rotate_ant_observations(np.asarray(obs, np.float64)[None], -self.heading)
        return self.policy(frame)[0].astype(np.float32)


_LAYERS = ("w0", "b0", "w1", "b1", "w2", "b2")


def save_expert(path: str | Path, weights: list[np.ndarray], obs_mean: np.ndarray, obs_var: np.ndarray,
                config: dict) -> str:
    """Write the expert atomically; returns its sha256."""
    tensors = {name: np.ascontiguousarray(w, np.float32) for name, w in zip(_LAYERS, weights)}
    tensors["obs_mean"] = np.asarray(obs_mean, np.float64)
    tensors["obs_var"] = np.asarray(obs_var, np.float64)
    meta = {_META_KEY: json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **config}, sort_keys=True)}
    path = Path(path)
    with atomic_output(path, "expert file") as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_expert(path: str | Path) -> HeadingPolicy:
    """Read an expert file (safetensors, no pickle); a one-line TenetError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise TenetError(f"PPO expert file {path} does not exist")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
        tensors = load_file(str(path))
        config = json.loads(meta[_META_KEY])
    except (SafetensorError, OSError, KeyError, json.JSONDecodeError, ValueError) as exc:
        raise TenetError(f"{path} is not a TeNet PPO expert file ({type(exc).__name__})") from None
    if config.get("format") != FORMAT or config.get("format_version") != FORMAT_VERSION:
        raise TenetError(f"{path} is not a TeNet PPO expert file (format {config.get('format')!r})")
    missing = [k for k in (*_LAYERS, "obs_mean", "obs_var") if k not in tensors]
    if missing:
        raise TenetError(f"{path} lacks {', '.join(missing)}")
    w = tuple(tensors[k].astype(np.float64) for k in _LAYERS)
    (w0, b0, w1, b1, w2, b2), obs_dim = w, w[0].shape[1]
    chained = w0.shape[0] == len(b0) == w1.shape[1] and w1.shape[0] == len(b1) == w2.shape[1] and w2.shape[0] == len(b2)
    if not (chained and tensors["obs_mean"].shape == tensors["obs_var"].shape == (obs_dim,)):
        raise TenetError(f"{path}: inconsistent layer shapes")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return HeadingPolicy(w, tensors["obs_mean"], tensors["obs_var"], config, digest)


def shipped_expert_path(suite_name: str) -> Path:
    """tenet/pretrained/<suite>-expert.safetensors: the PPO expert the shipped datasets use."""
    return Path(str(resources.files("tenet.pretrained") / f"{suite_name}-expert.safetensors"))


def resolve_ppo_expert(suite_name: str, choice: str) -> Path:
    """--expert "ppo" -> the shipped expert file; anything else is a path to an expert file."""
    path = shipped_expert_path(suite_name) if choice == "ppo" else Path(choice)
    if not path.is_file():
        what = f"the shipped PPO expert for {suite_name}" if choice == "ppo" else f"expert {choice!r}"
        raise TenetError(f"{what} is not a file ({path}); use mppi, ppo or a PPO expert .safetensors file")
    return path
