"""The exporter on locomotion policies: other obs/action sizes (20->6 cheetah, 27->8 ant), parity
inside the locomotion envs, float32 and int8.

Tolerances are test_parity.py's: C == the float32 emulation bit for bit; a random-weight policy
within 1e-5 of torch and 1e-6 of the float64 reference. No locomotion checkpoint is shipped yet
(README, Locomotion); the shipped-checkpoint and `tenet-export --checkpoint cheetah-vel` tests of
commit f189caa come back with it.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tenet.codegen.cpolicy import make_c_policy
from tenet.codegen.instantiate import load
from _helpers import unit

SHAPES = {"cheetah-vel": (20, 6), "ant-dir": (27, 8)}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def loco(request, tmp_path_factory):
    from tenet.checkpoint import random_checkpoint

    suite = request.param
    obs_dim, act_dim = SHAPES[suite]
    path = random_checkpoint(tmp_path_factory.mktemp("loco") / f"{suite}.safetensors", suite=suite,
                             obs_dim=obs_dim, act_dim=act_dim, seed=3)
    return suite, load(path)


def closed_loop_errors(cpol, suite_name: str, steps: int) -> tuple[int, float, float, float]:
    """Drive a held-out task's env with the C policy; worst |C - torch|, |C - f64|, |C - emulation|."""
    from tenet.suites import get_suite

    suite = get_suite(suite_name)
    env = suite.make_env(suite.test_tasks[0], "test", 0)
    obs, _ = env.reset(seed=0)
    worst_torch = worst_ref = worst_exact = 0.0
    n = 0
    for n in range(1, steps + 1):
        a = cpol(obs)
        with torch.no_grad():
            t = cpol.torch_policy(torch.as_tensor(np.asarray(obs, np.float32)[None])).numpy()[0]
        worst_torch = max(worst_torch, float(np.abs(a - t).max()))
        worst_ref = max(worst_ref, float(np.abs(a - cpol.reference_f64(obs[None])[0]).max()))
        worst_exact = max(worst_exact, float(np.abs(a - cpol.reference(obs)).max()))
        assert a.shape == (suite.act_dim,) and np.all(np.abs(a) <= 1.0)
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    return n, worst_torch, worst_ref, worst_exact


def test_random_locomotion_policy_parity_in_its_env(loco):
    suite, ck = loco
    cpol = make_c_policy(ck, unit(11), sentence="move forward")
    assert cpol.obs_dim == SHAPES[suite][0] and cpol.act_dim == SHAPES[suite][1]
    steps, d_torch, d_ref, d_exact = closed_loop_errors(cpol, suite, 120)
    print(f"{suite}: {steps} MuJoCo steps, max |C - torch| {d_torch:.3g}, |C - f64| {d_ref:.3g}")
    assert steps >= 10
    assert d_exact == 0.0 and d_torch <= 1e-5 and d_ref <= 1e-6


def test_random_locomotion_policy_int8_matches_its_reference(loco):
    suite, ck = loco
    obs_dim = SHAPES[suite][0]
    calib = (ck.obs_mean + ck.obs_std * np.random.default_rng(7).normal(size=(400, obs_dim))).astype(np.float32)
    cpol = make_c_policy(ck, unit(12), sentence="move forward", precision="int8", calibration=calib)
    obs = (ck.obs_mean + ck.obs_std * np.random.default_rng(8).normal(size=(300, obs_dim))).astype(np.float32)
    c = np.stack([cpol(o) for o in obs])
    assert c.shape == (300, SHAPES[suite][1])
    assert np.array_equal(c, np.stack([cpol.reference(o) for o in obs])), "int8 C differs from its numpy reference"
