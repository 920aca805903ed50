"""The exporter on locomotion policies: other obs/action sizes (20->6 cheetah, 27->8 ant), parity
inside the locomotion envs, float32 and int8.

Tolerances are test_parity.py's: C == the float32 emulation bit for bit; a random-weight policy
within 1e-5 of torch and 1e-6 of the float64 reference; a trained (shipped) one within 1e-4.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from tenet.codegen.parity import make_c_policy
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


SHIPPED_LOCOMOTION = {"cheetah-vel": (20, 6), "cheetah-dir": (20, 6), "ant-dir": (27, 8)}  # obs, act


def test_the_shipped_locomotion_checkpoints_are_in_the_package():
    from tenet.pretrained import default_checkpoint_path

    for name, dims in SHIPPED_LOCOMOTION.items():
        ck = load(default_checkpoint_path(name))
        assert ck.suite == name and (ck.spec.obs_dim, ck.spec.act_dim) == dims


@pytest.mark.parametrize("name", list(SHIPPED_LOCOMOTION))
def test_shipped_locomotion_checkpoint_parity_in_its_env(name):
    from tenet.pretrained import default_checkpoint_path

    ck = load(default_checkpoint_path(name))
    k = len(ck.train_texts) // 2
    cpol = make_c_policy(ck, ck.train_embeddings[k], sentence=ck.train_texts[k])
    from tenet.suites import get_suite

    s = get_suite(name)
    steps, d_torch, d_ref, d_exact = closed_loop_errors(cpol, s.make_env(s.test_tasks[0], "test", 0), 200)
    print(f"shipped {name}: {steps} MuJoCo steps, max |C - torch| {d_torch:.3g}, |C - f64| {d_ref:.3g}")
    assert d_exact == 0.0 and d_torch <= 1e-4 and d_ref <= 1e-4


def test_export_cli_cheetah_vel(tmp_path):
    from tenet.codegen.host import load_header
    from tenet.codegen.instantiate import instantiate
    from tenet.pretrained import default_checkpoint_path

    sentence = "Move forward with target velocity 1.2 m/s"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.cli", sentence, "--checkpoint", "cheetah-vel",
                           "-o", "cheetah.h"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=180)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "cheetah.h").read_text()
    assert "Suite:         cheetah-vel" in text
    assert re.search(r"#define \w+_OBS_DIM 20\b", text) and re.search(r"#define \w+_ACT_DIM 6\b", text)
    # the header compiles and matches torch for the sentence it was made from
    cpol = load_header(tmp_path / "cheetah.h")
    policy = instantiate(load(default_checkpoint_path("cheetah-vel")), sentence)
    obs = (policy.obs_mean + policy.obs_std * np.random.default_rng(9).normal(size=(200, 20))).astype(np.float32)
    c = np.stack([cpol(o) for o in obs])
    with torch.no_grad():
        t = policy.torch_policy()(torch.as_tensor(obs)).numpy()
    assert np.abs(c - t).max() <= 1e-4
