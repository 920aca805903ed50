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

from tenet.codegen.cpolicy import make_c_policy
from tenet.codegen.instantiate import load
from _helpers import closed_loop_errors, unit

SHAPES = {"cheetah-vel": (20, 6), "ant-dir": (27, 8)}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def loco(request, tmp_path_factory):
    from tenet.checkpoint import random_checkpoint

    suite = request.param
    obs_dim, act_dim = SHAPES[suite]
    path = random_checkpoint(tmp_path_factory.mktemp("loco") / f"{suite}.safetensors", suite=suite,
                             obs_dim=obs_dim, act_dim=act_dim, seed=3)
    return suite, load(path)


def test_random_locomotion_policy_parity_in_its_env(loco):
    suite, ck = loco
    cpol = make_c_policy(ck, unit(11), sentence="move forward")
    assert cpol.obs_dim == SHAPES[suite][0] and cpol.act_dim == SHAPES[suite][1]
    from tenet.suites import get_suite

    s = get_suite(suite)
    steps, d_torch, d_ref, d_exact = closed_loop_errors(cpol, s.make_env(s.test_tasks[0], "test", 0), 120)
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
