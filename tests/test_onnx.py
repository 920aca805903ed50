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


def isnan_isinf_model(model: onnx.ModelProto) -> onnx.ModelProto:
    """The same graph with the guards this exporter wrote before: IsNaN/IsInf/Or on the input and
    IsNaN on the output (the reference semantics of the comparison guards)."""
    from onnx import helper

    old = onnx.ModelProto()
    old.CopyFrom(model)
    nodes = []
    for n in model.graph.node:
        if n.output[0] == "obs_abs":
            nodes += [helper.make_node("IsNaN", ["obs"], ["obs_nan"]), helper.make_node("IsInf", ["obs"], ["obs_inf"]),
                      helper.make_node("Or", ["obs_nan", "obs_inf"], ["obs_bad"]),
                      helper.make_node("Where", ["obs_bad", "obs_mean", "obs"], ["obs_clean"])]
        elif n.output[0] == "y_not_nan":
            nodes.append(helper.make_node("IsNaN", [n.input[0]], ["y_nan"]))
        elif n.output[0] == "y_clean":
            nodes.append(helper.make_node("Where", ["y_nan", "zero", n.input[1]], ["y_clean"]))
        elif n.output[0] not in ("obs_finite", "obs_clean"):
            nodes.append(n)
    del old.graph.node[:]
    old.graph.node.extend(nodes)
    onnx.checker.check_model(old, full_check=True)
    return old


def hostile_obs(n: int = 2000) -> np.ndarray:
    """Finite, NaN, +inf, -inf, +-FLT_MAX and huge entries (huge ones overflow to +-inf after
    normalising, and inf - inf gives NaN inside the first MatMul: the output guard's case)."""
    rng = np.random.default_rng(11)
    obs = (rng.normal(size=(n, 39)) * 3).astype(np.float32)
    specials = np.array([np.nan, np.inf, -np.inf, np.finfo(np.float32).max, -np.finfo(np.float32).max, 3e38, -3e38,
                         1e-45, -0.0], np.float32)
    mask = rng.random(obs.shape) < 0.1
    obs[mask] = rng.choice(specials, size=int(mask.sum()))
    obs[::17] = np.where(rng.random((len(obs[::17]), 39)) < 0.5, -3e38, 3e38).astype(np.float32)
    obs[1] = np.nan
    obs[2] = np.inf
    obs[3] = -np.inf
    return obs


def test_graph_has_no_isnan_isinf_and_equals_the_isnan_graph(policy):
    """Runtimes without IsNaN/IsInf (onnx2c, micro runtimes) can read the graph; ONNX Runtime gives
    the very bits of the IsNaN/IsInf version on finite and non-finite observations, batch 1 too."""
    model = onnx.load_from_string(onnx_bytes(policy))
    ops = {n.op_type for n in model.graph.node}
    assert not ops & {"IsNaN", "IsInf"}, ops
    assert ops <= {"Abs", "LessOrEqual", "Where", "Sub", "Div", "MatMul", "Add", "Relu", "Equal", "Clip"}, ops
    obs = hostile_obs()
    new = ort_session(model.SerializeToString())
    old = ort_session(isnan_isinf_model(model).SerializeToString())
    got, want = new.run(None, {"obs": obs})[0], old.run(None, {"obs": obs})[0]
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), np.argwhere(got != want)[:10]
    assert np.all(np.isfinite(got)) and np.all(np.abs(got) <= 1)
    for k in (1, 2, 3, 17):
        one = new.run(None, {"obs": obs[k : k + 1]})[0]
        assert np.array_equal(one.view(np.uint32), want[k : k + 1].view(np.uint32))
    # the output guard really fired: the last layer's sums hold NaN on some rows
    from onnx import TensorProto, helper

    probe = onnx.ModelProto()
    probe.CopyFrom(model)
    last = next(n for n in model.graph.node if n.output[0] == "y_not_nan").input[0]
    probe.graph.output.append(helper.make_tensor_value_info(last, TensorProto.FLOAT, None))
    z = ort_session(probe.SerializeToString()).run([last], {"obs": obs})[0]
    assert np.isnan(z).any() and np.isfinite(z).any()


def test_onnx_reference_evaluator_reads_it(policy):
    """A second runtime: onnx's own reference evaluator (numpy) agrees with ONNX Runtime."""
    from onnx.reference import ReferenceEvaluator

    model = onnx.load_from_string(onnx_bytes(policy))
    obs = hostile_obs(300)
    got = ReferenceEvaluator(model).run(None, {"obs": obs})[0]
    want = ort_session(model.SerializeToString()).run(None, {"obs": obs})[0]
    assert np.all(np.isfinite(got)) and np.abs(got - want).max() <= 1e-5
