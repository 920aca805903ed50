"""C policy (compiled header through cffi) == PyTorch == references, in and out of MuJoCo.

Tolerances: C vs the float32 emulation of the header's own operation order
(codegen/emulate_f32.py): 0, bit for bit. C vs torch float32 <= 1e-5 and vs the float64 numpy
reference <= 1e-6 on the small random-weight policy; a trained policy (larger weights,
cancellation) accumulates float32 rounding of ~1e-5 in torch and C alike, so the shipped one is
held to 1e-4 against both, and to 0 against the emulation.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tenet.codegen.host import compile_policy
from tenet.codegen.parity import make_c_policy
from tenet.codegen.instantiate import instantiate, load
from _helpers import closed_loop_errors, unit

TOL_TORCH = 1e-5
TOL_REF = 1e-6
TOL_TRAINED = 1e-4


@pytest.fixture(scope="module")
def cpol(ckpt):
    return make_c_policy(ckpt, unit(0), sentence="push the puck to the goal")


def torch_act(cpol, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return cpol.torch_policy(torch.as_tensor(np.asarray(obs, np.float32))).numpy()


def assert_close(actual, expected, tol, what):
    diff = np.abs(np.asarray(actual, np.float64) - np.asarray(expected, np.float64))
    bad = np.argwhere(diff > tol)
    lines = [f"  {tuple(i)}: {actual[tuple(i)]!r} vs {expected[tuple(i)]!r}" for i in bad[:10]]
    assert bad.size == 0, f"{what}: {len(bad)} mismatches > {tol} (max {diff.max():.3g})\n" + "\n".join(lines)


def test_random_observations(cpol):
    obs = (np.random.default_rng(1).normal(size=(2000, 39)) * 2.0).astype(np.float32)
    c = np.stack([cpol(o) for o in obs])
    assert_close(c, torch_act(cpol, obs), TOL_TORCH, "C vs torch")
    assert_close(c, cpol.reference_f64(obs), TOL_REF, "C vs float64 reference")
    assert_close(c, cpol.reference(obs), 0.0, "C vs float32 emulation")
    assert np.array_equal(c, cpol.batch(obs)), "batch entry point differs from single calls"


def test_non_finite_observations(cpol):
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(600, 39)).astype(np.float32)
    specials = np.array([np.nan, np.inf, -np.inf], np.float32)
    for k in range(600):
        idx = rng.choice(39, size=1 + k % 39, replace=False)
        obs[k, idx] = specials[rng.integers(0, 3, size=idx.size)]
    obs[-1, :] = np.nan
    obs[-2, :] = 1e30  # finite but huge: normalises to ~1e30, clip must hold
    c = np.stack([cpol(o) for o in obs])
    assert np.all(np.isfinite(c)) and np.all(np.abs(c) <= 1.0)
    assert_close(c[:-2], torch_act(cpol, obs[:-2]), TOL_TORCH, "C vs torch (non-finite obs)")
    assert_close(c[:-2], cpol.reference_f64(obs[:-2]), TOL_REF, "C vs reference (non-finite obs)")
    assert_close(c, cpol.reference(obs), 0.0, "C vs float32 emulation (non-finite obs)")
    # an all-NaN observation is the training mean: the same action as feeding the mean itself
    assert np.array_equal(c[-1], cpol(cpol.concrete.obs_mean))


def test_saturating_policy_clips(ckpt):
    """Large weights push most outputs past ±1: clipping (and only clipping) decides them."""
    p = instantiate(ckpt, "saturate", embedding=unit(3))
    from dataclasses import replace

    big = replace(p, flat=(p.flat * 40.0).astype(np.float32))
    c = compile_policy(big)
    obs = np.random.default_rng(4).normal(size=(300, 39)).astype(np.float32)
    a = np.stack([c(o) for o in obs])
    assert (np.abs(a) == 1.0).mean() > 0.3
    assert_close(a, big.reference_act(obs), TOL_REF * 40, "saturated C vs reference")


def test_closed_loop_metaworld_parity(cpol):
    """The C policy drives real MT10 envs; at every step torch and the reference see the same obs."""
    from tenet.suites import get_suite

    suite = get_suite("mt10")
    worst_torch = worst_ref = worst_exact = 0.0
    steps = 0
    for k, task in enumerate(suite.task_names[::3]):  # 4 of the 10 tasks keep the test fast
        env = suite.make_env(task, "test", k % suite.n_variations(task, "test"))
        n, d_torch, d_ref, d_exact = closed_loop_errors(cpol, env, 50, seed=k)
        steps += n
        worst_torch, worst_ref, worst_exact = max(worst_torch, d_torch), max(worst_ref, d_ref), max(worst_exact, d_exact)
    print(f"{steps} MuJoCo steps: max |C - torch| = {worst_torch:.3g}, max |C - reference| = {worst_ref:.3g}")
    assert worst_torch <= TOL_TORCH and worst_ref <= TOL_REF and worst_exact == 0.0


def test_shipped_checkpoint_parity():
    from tenet.errors import TenetError
    from tenet.pretrained import default_checkpoint_path

    try:
        path = default_checkpoint_path("mt50")
    except TenetError as exc:
        print(f"skipping: {exc}")
        pytest.skip(f"shipped mt50 checkpoint absent: {exc}")
    ck = load(path)
    z = ck.train_embeddings[0]
    c = make_c_policy(ck, z, sentence=ck.train_texts[0])
    obs = (ck.obs_mean + ck.obs_std * np.random.default_rng(5).normal(size=(500, ck.spec.obs_dim))).astype(np.float32)
    a = np.stack([c(o) for o in obs])
    assert_close(a, c.reference(obs), 0.0, "shipped: C vs float32 emulation")
    assert_close(a, torch_act(c, obs), TOL_TRAINED, "shipped: C vs torch")
    assert_close(a, c.reference_f64(obs), TOL_TRAINED, "shipped: C vs float64 reference")
