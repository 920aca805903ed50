"""Small helpers shared by the tests (pytest puts tests/ on sys.path)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np


def unit(seed: int, dim: int = 384) -> np.ndarray:
    """A deterministic random unit vector: a stand-in sentence embedding."""
    z = np.random.default_rng(seed).normal(size=dim).astype(np.float32)
    return z / np.linalg.norm(z)


def closed_loop_errors(cpol, env, steps: int, seed: int = 0) -> tuple[int, float, float, float]:
    """Let the C policy drive `env` for up to `steps` steps, comparing at every observation.

    Returns (steps taken, worst |C - torch|, worst |C - float64 reference|, worst |C - float32
    emulation|); every action is also checked to lie in [-1, 1].
    """
    import torch

    obs, _ = env.reset(seed=seed)
    worst_torch = worst_ref = worst_exact = 0.0
    n = 0
    for n in range(1, steps + 1):
        a = cpol(obs)
        with torch.no_grad():
            t = cpol.torch_policy(torch.as_tensor(np.asarray(obs, np.float32)[None])).numpy()[0]
        worst_torch = max(worst_torch, float(np.abs(a - t).max()))
        worst_ref = max(worst_ref, float(np.abs(a - cpol.reference_f64(obs[None])[0]).max()))
        worst_exact = max(worst_exact, float(np.abs(a - cpol.reference(obs)).max()))
        assert a.shape == (cpol.act_dim,) and np.all(np.abs(a) <= 1.0)
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    return n, worst_torch, worst_ref, worst_exact


def run_recipe(module: str, *argv: str) -> subprocess.CompletedProcess:
    """`python -m tenet.recipes.<module> ARGV...` in a fresh interpreter, its output captured."""
    return subprocess.run([sys.executable, "-m", f"tenet.recipes.{module}", *argv], capture_output=True, text=True,
                          timeout=120)
