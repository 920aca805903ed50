"""PPO experts at collection time: one goal-conditioned policy serves every task of a suite.

Why: TeNet clones whatever expert it is given, and the MPPI planner's actions are a noisy
function of the state (they carry the planner's random draws), so cloned MPPI policies stand
rather than walk (docs/notes).  A policy trained by RL is a smooth function of the state, which is
what behaviour cloning needs.  How the goal reaches the actor is the file's `frame`:
- "heading" (Ant-Dir): the ant's dynamics and reward are invariant under a rotation about the
  vertical (tenet/suites/locomotion/symmetry.py), so the expert for heading theta is the heading-0
  expert applied to the observation rotated by -theta;
- "goal-input" (Cheetah-Vel, Cheetah-Dir): the goal (the target speed in m/s, or the direction
  +1/-1) is one more input after the observation.
The trainer is experts/ppo_train.py (torch); this module is numpy only, so collection workers
never import torch.

The expert file is safetensors (the actor's weights, the observation mean and variance) with a
JSON config in its metadata; loading never unpickles.

    python -m tenet.cli.ppo --suite ant-dir --steps 1000000 --seed 2 --out ant-dir-expert.safetensors
    python -m tenet.cli.ppo --suite cheetah-vel --steps 1000000 --out cheetah-vel-expert.safetensors
    python -m tenet.cli.ppo --suite cheetah-dir --steps 1000000 --out cheetah-dir-expert.safetensors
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
FRAMES = ("heading", "goal-input")
"""how the goal reaches the actor; files written before goal-input existed are "heading" files"""


def normalise(obs: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    return np.clip((obs - mean) / np.sqrt(var + 1e-8), -OBS_CLIP, OBS_CLIP)


def frame_input_dim(frame: str, obs_dim: int) -> int:
    return obs_dim + (frame == "goal-input")


def suite_frame(suite: Any) -> str:
    """The frame a suite's PPO expert uses; a TenetError for suites PPO does not serve."""
    if suite.ppo_frame in FRAMES:
        return suite.ppo_frame
    raise TenetError(f"the PPO expert serves the locomotion suites (ant-dir, cheetah-vel, cheetah-dir), "
                     f"not {suite.name}")


def check_expert_fits(suite: Any, policy: "HeadingPolicy", where: str) -> None:
    """Refuse an expert file made for another suite or frame before any episode runs."""
    made_for = policy.config.get("suite")
    if made_for is not None and made_for != suite.name:
        raise TenetError(f"{where} is a PPO expert for {made_for}, not {suite.name}")
    frame = suite_frame(suite)
    if policy.frame != frame or policy.weights[0].shape[1] != frame_input_dim(frame, suite.obs_dim):
        raise TenetError(f"{where} takes {policy.weights[0].shape[1]} inputs ({policy.frame} frame); "
                         f"{suite.name} needs {frame_input_dim(frame, suite.obs_dim)} ({frame} frame)")


def goal_frame(frame: str, obs: np.ndarray, goal: np.ndarray | float) -> np.ndarray:
    """Observations (N, d) and their goals (scalar or (N,); heading frame: radians) -> actor input."""
    if frame == "heading":
        return rotate_ant_observations(obs, -np.asarray(goal, np.float64))
    column = np.broadcast_to(np.asarray(goal, np.float64), obs.shape[:1])[:, None]
    return np.concatenate([np.asarray(obs, np.float64), column], axis=1)


# -- the expert at collection time (numpy) -----------------------------------------------------------

@dataclass(frozen=True)
class HeadingPolicy:
    """The trained actor: goal-frame input (`goal_frame`) -> mean action (tanh MLP), numpy only."""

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

    @property
    def frame(self) -> str:
        return self.config.get("frame", "heading")


class PPOExpert:
    """Expert for one goal (the suite's units: degrees for a heading, m/s for a speed)."""

    def __init__(self, policy: HeadingPolicy, goal: float):
        self.policy = policy
        self.goal = math.radians(float(goal)) if policy.frame == "heading" else float(goal)

    def act(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        x = goal_frame(self.policy.frame, np.asarray(obs, np.float64)[None], self.goal)
        return self.policy(x)[0].astype(np.float32)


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
    if config.get("frame", "heading") not in FRAMES:
        raise TenetError(f"{path}: unknown frame {config.get('frame')!r} (known: {', '.join(FRAMES)})")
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
