"""The locomotion envs register the Gymnasium way: on `import tenet`, as "module:Class" entry
points, and every registered env passes Gymnasium's own checker."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import tenet  # noqa: F401  (registers the ids)
from tenet.suites.locomotion import ENV_IDS, MAX_EPISODE_STEPS
from tenet.suites.locomotion.envs import MAX_STEPS


def _fresh(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_import_tenet_registers_the_envs_in_a_fresh_interpreter():
    proc = _fresh("import gymnasium, tenet\n"
                  "env = gymnasium.make('tenet/AntDir-v0', direction_deg=43.2)\n"
                  "print(type(env.unwrapped).__name__, env.unwrapped.direction_deg, env.spec.max_episode_steps)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["AntDirEnv", "43.2", "200"]


def test_the_module_prefixed_id_needs_no_import():
    proc = _fresh("import gymnasium\n"
                  "env = gymnasium.make('tenet:tenet/HalfCheetahVel-v0', target_velocity=2.5)\n"
                  "print(env.unwrapped.target_velocity)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "2.5"


def test_without_the_import_the_namespace_is_unknown():
    """What `import tenet` adds: a fresh interpreter that never imports it does not know the ids."""
    proc = _fresh("import gymnasium\ngymnasium.make('tenet/AntDir-v0')")
    assert proc.returncode != 0 and "NamespaceNotFound" in proc.stderr


def test_registration_is_idempotent_and_its_horizon_is_the_envs():
    from tenet.suites.locomotion import register_envs

    register_envs()
    assert MAX_EPISODE_STEPS == MAX_STEPS
    for env_id, entry in ENV_IDS.items():
        assert gym.spec(env_id).entry_point == entry and gym.spec(env_id).max_episode_steps == MAX_STEPS


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_gymnasium_check_env_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()
