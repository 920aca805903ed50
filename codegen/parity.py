"""The C backend of `tenet-eval --backend c`: checkpoint + sentence embedding -> compiled header.

`tenet-eval` names this factory by the string "tenet.codegen.parity:make_c_policy" and imports it
at its CLI boundary, so no module of `tenet/` imports `tenet.codegen`. The callable it returns
carries its references (torch policy, bit-exact numpy twin), which is what parity checks compare
the C actions against.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from tenet.codegen.calibration import quantize_policy
from tenet.codegen.emulate_f32 import exact_f32_act
from tenet.codegen.host import compile_policy
from tenet.codegen.instantiate import instantiate
from tenet.errors import TenetError


def make_c_policy(ckpt, embedding: np.ndarray, sentence: str = "(embedding)", precision: str = "f32",
                  calibration: np.ndarray | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """For `tenet-eval --backend c`: checkpoint + one sentence embedding (d,) -> C policy callable.

    The callable maps a raw observation (obs_dim,) to a float32 action (act_dim,). Its attribute
    `.torch_policy` is the matching (float) tenet.policy.TorchPolicy and `.reference` the
    bit-exact numpy reference of the compiled arithmetic (obs -> act): emulate_f32.exact_f32_act
    for f32 (whose float64 counterpart is `.reference_f64`), quantize.QuantizedPolicy.act for int8,
    whose `.quantized` it also is. int8 calibrates on the instructed task's expert states unless `calibration` is given.
    """
    policy = instantiate(ckpt, sentence, embedding=np.asarray(embedding, dtype=np.float32))
    if precision == "int8":
        q = quantize_policy(policy, calibration, prog="tenet-eval")
        cpol = compile_policy(q, precision="int8")
        cpol.quantized = q  # type: ignore[attr-defined]
        cpol.reference = q.act  # type: ignore[attr-defined]
    elif precision == "f32":
        cpol = compile_policy(policy)
        cpol.reference = lambda obs: exact_f32_act(policy, obs)  # type: ignore[attr-defined]
        cpol.reference_f64 = policy.reference_act  # type: ignore[attr-defined]
    else:
        raise TenetError(f"unknown precision {precision!r} (choose f32 or int8)")
    cpol.concrete = policy  # type: ignore[attr-defined]
    cpol.torch_policy = policy.torch_policy()  # type: ignore[attr-defined]
    return cpol
