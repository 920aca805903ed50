"""ONNX export: valid opset-17 model, ONNX Runtime == PyTorch within 1e-5, deterministic bytes."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from tenet.codegen.emit_onnx import OPSET, onnx_bytes, ort_session
from tenet.codegen.instantiate import instantiate, load


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    from tenet.checkpoint import random_checkpoint

    ck = load(random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.safetensors", suite="mt10"))
    z = np.random.default_rng(0).normal(size=384).astype(np.float32)
    return instantiate(ck, "open the drawer", embedding=z / np.linalg.norm(z))


def test_model_is_valid_and_deterministic(policy):
    data = onnx_bytes(policy, command="pytest")
    model = onnx.load_from_string(data)
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version >= 17 and OPSET >= 17
    props = {p.key: p.value for p in model.metadata_props}
    assert props["sentence"] == "open the drawer" and props["checkpoint_sha256"] == policy.checkpoint_sha256
    assert onnx_bytes(policy, command="pytest") == data


def test_onnxruntime_matches_torch(policy):
    sess = ort_session(onnx_bytes(policy))
    rng = np.random.default_rng(1)
    obs = (rng.normal(size=(1000, 39)) * 3).astype(np.float32)
    obs[::3, rng.integers(0, 39)] = np.nan
    obs[::5, rng.integers(0, 39)] = np.inf
    obs[::7, rng.integers(0, 39)] = -np.inf
    obs[-1] = np.nan
    got = sess.run(None, {"obs": obs})[0]
    with torch.no_grad():
        want = policy.torch_policy()(torch.from_numpy(obs)).numpy()
    assert np.all(np.isfinite(got)) and np.all(np.abs(got) <= 1)
    diff = np.abs(got - want)
    assert diff.max() <= 1e-5, f"max |ort - torch| = {diff.max()} at {np.unravel_index(diff.argmax(), diff.shape)}"
    # batch 1 (the control-loop shape) gives the same answer
    one = sess.run(None, {"obs": obs[:1]})[0]
    assert np.abs(one - want[:1]).max() <= 1e-5
