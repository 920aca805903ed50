"""Meta-World's scripted policies as experts, with clipped labels and the hidden goal restored.

The scripted policies parse the full 39-d observation, goal included.  In ML1 the policy's
observation hides the goal, so the expert rebuilds the full observation from the env's true
goal (`env.unwrapped._target_pos`); the stored observation stays goal-free.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

# `metaworld.policies.policy.move` warns on every step whose response exceeds 1 (most steps);
# the env clips anyway and so do we, so this particular warning carries no information.
warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")

GOAL = slice(36, 39)


class MetaWorldExpert:
    """`act(obs, env)` -> clean expert action clipped to [-1, 1], float64 (4,)."""

    def __init__(self, env_name: str, goal_hidden: bool = False):
        from metaworld.policies import ENV_POLICY_MAP

        self.env_name = env_name
        self.goal_hidden = goal_hidden
        self.policy = ENV_POLICY_MAP[env_name]()

    def full_obs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """The observation the scripted policy expects (true goal in obs[36:39])."""
        obs = np.asarray(obs, dtype=np.float64)
        if not self.goal_hidden:
            return obs
        full = obs.copy()
        full[GOAL] = env.unwrapped._target_pos
        return full

    def act_raw(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """The scripted policy's unclipped action (entries may exceed 1)."""
        return np.asarray(self.policy.get_action(self.full_obs(obs, env)), dtype=np.float64)

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return np.clip(self.act_raw(obs, env), -1.0, 1.0)
