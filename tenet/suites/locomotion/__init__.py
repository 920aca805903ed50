"""MuJoCo locomotion (Cheetah-Vel, Cheetah-Dir, Ant-Dir): envs.py, suites.py, symmetry.py.

This package's own import stays light (Gymnasium only): `import tenet` registers the ids below, and
Gymnasium imports the env module only when an env is made.

    gymnasium.make("tenet/HalfCheetahVel-v0", target_velocity=1.2)
    gymnasium.make("tenet/HalfCheetahDir-v0", direction=-1)
    gymnasium.make("tenet/AntDir-v0", direction_deg=43.2)
    gymnasium.make("tenet:tenet/AntDir-v0")    # Gymnasium imports tenet itself
"""

from __future__ import annotations

import gymnasium as gym

MAX_EPISODE_STEPS = 200  # the envs' horizon (envs.MAX_STEPS), kept here so registering imports no MuJoCo

ENV_IDS = {
    "tenet/HalfCheetahVel-v0": "tenet.suites.locomotion.envs:HalfCheetahVelEnv",
    "tenet/HalfCheetahDir-v0": "tenet.suites.locomotion.envs:HalfCheetahDirEnv",
    "tenet/AntDir-v0": "tenet.suites.locomotion.envs:AntDirEnv",
}


def register_envs() -> None:
    """Register the three ids with Gymnasium (idempotent)."""
    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=MAX_EPISODE_STEPS)
