"""ConcretePolicy -> an ONNX model (opset 17) with the same semantics as the C header.

Built with onnx.helper directly (no torch.onnx / onnxscript): input `obs` (batch, obs_dim) raw
float32, output `act` (batch, act_dim). The graph contains the whole deployed function:
non-finite entries -> training mean, (x - mean) / std, MatMul + Add (+ Relu) per layer,
NaN -> 0 and Clip to [-1, 1]. Deterministic: same policy -> same bytes.

The two guards use only comparisons and Where, which every runtime and converter has: IsNaN and
IsInf are missing from embedded and code-generating runtimes (onnx2c stops at IsNaN and has no
IsInf). "finite" is |x| <= FLT_MAX (false for NaN, which compares false with everything, and for
+-inf), and "not NaN" is x == x. FLT_MAX rather than an inf constant: a generator that prints
its constants as C literals writes a finite one correctly. ONNX Runtime gives the same bits as
the IsNaN/IsInf graph this module wrote before (tests/test_onnx.py).
"""

from __future__ import annotations

import numpy as np

from tenet.codegen.emit_c import GENERATOR_VERSION
from tenet.codegen.instantiate import ConcretePolicy

OPSET = 17
PRODUCER = "tenet-export"


def build_model(policy: ConcretePolicy, command: str = ""):
    """The onnx.ModelProto of one concrete policy (onnx is imported here, on first use: it is a
    heavy optional dependency the C path never needs)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    spec = policy.spec
    inits = [
        numpy_helper.from_array(np.asarray(policy.obs_mean, np.float32), "obs_mean"),
        numpy_helper.from_array(np.asarray(policy.obs_std, np.float32), "obs_std"),
        numpy_helper.from_array(np.array(-1.0, np.float32), "act_min"),
        numpy_helper.from_array(np.array(1.0, np.float32), "act_max"),
        numpy_helper.from_array(np.array(0.0, np.float32), "zero"),
        numpy_helper.from_array(np.array(np.finfo(np.float32).max, np.float32), "finite_max"),
    ]
    nodes = [
        helper.make_node("Abs", ["obs"], ["obs_abs"]),
        helper.make_node("LessOrEqual", ["obs_abs", "finite_max"], ["obs_finite"]),  # NaN, +-inf: false
        helper.make_node("Where", ["obs_finite", "obs", "obs_mean"], ["obs_clean"]),
        helper.make_node("Sub", ["obs_clean", "obs_mean"], ["obs_centred"]),
        helper.make_node("Div", ["obs_centred", "obs_std"], ["h_in"]),
    ]
    layers = policy.layers
    h = "h_in"
    for k, (w, b) in enumerate(layers):
        inits.append(numpy_helper.from_array(np.ascontiguousarray(np.asarray(w, np.float32).T), f"w{k}"))  # (in, out)
        inits.append(numpy_helper.from_array(np.asarray(b, np.float32), f"b{k}"))
        nodes.append(helper.make_node("MatMul", [h, f"w{k}"], [f"mm{k}"]))
        nodes.append(helper.make_node("Add", [f"mm{k}", f"b{k}"], [f"z{k}"]))
        h = f"z{k}"
        if k < len(layers) - 1:
            nodes.append(helper.make_node("Relu", [h], [f"h{k}"]))
            h = f"h{k}"
    nodes += [
        helper.make_node("Equal", [h, h], ["y_not_nan"]),  # NaN != NaN
        helper.make_node("Where", ["y_not_nan", h, "zero"], ["y_clean"]),
        helper.make_node("Clip", ["y_clean", "act_min", "act_max"], ["act"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tenet_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", spec.obs_dim])],
        [helper.make_tensor_value_info("act", TensorProto.FLOAT, ["batch", spec.act_dim])],
        initializer=inits,
        doc_string=f"TeNet policy for: {policy.sentence}",
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name=PRODUCER,
        producer_version=GENERATOR_VERSION,
        doc_string=(
            f"TeNet {spec.describe()} ({spec.param_count} parameters), raw observation in, action in [-1, 1] out; "
            "non-finite observation entries are replaced by the training mean."
        ),
    )
    model.ir_version = 8  # readable by onnxruntime >= 1.10
    meta = {
        "sentence": policy.sentence,
        "checkpoint_sha256": policy.checkpoint_sha256,
        "checkpoint": policy.checkpoint_path.name,
        "encoder": policy.encoder,
        "suite": policy.suite,
        "precision": "f32",
        "architecture": spec.describe(),
        "param_count": str(spec.param_count),
        "nearest_task": policy.nearest.task,
        "nearest_text": policy.nearest.text,
        "nearest_cosine": f"{policy.nearest.cosine:.6f}",
        "command": command,
    }
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return model


def onnx_bytes(policy: ConcretePolicy, command: str = "") -> bytes:
    return build_model(policy, command).SerializeToString(deterministic=True)


def ort_session(model_bytes: bytes, threads: int = 1):
    """An onnxruntime session limited to `threads` (1 for the benchmark's one-core rule)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = threads
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    return ort.InferenceSession(model_bytes, sess_options=opts, providers=["CPUExecutionProvider"])
