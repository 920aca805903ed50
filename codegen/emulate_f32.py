"""The float32 header's arithmetic, operation for operation, in numpy: a bit-exact reference.

Why: a float64 reference only bounds the C policy to float32's accumulated rounding (about 1e-5
on trained policies, as large as PyTorch's own error), so it cannot tell a kernel bug of 1e-5 from
rounding. The generated kernel is specified down to the operation order (runtime_c/tenet_f32.h,
compiled with -ffp-contract=off): x = (obs - mean) / std with non-finite obs replaced by the
mean; per layer y = b, then y = y + x[i] * W[i, :] for i ascending, each product and sum rounded
to float32; ReLU between layers (x > 0 ? x : 0, so a NaN becomes 0 there too); NaN -> 0; clip to
[-1, 1]. IEEE-754 float32 numpy does the very same roundings, so C and this emulation must agree
bit for bit on every target.
"""

from __future__ import annotations

import numpy as np


def exact_f32_act(policy, obs: np.ndarray) -> np.ndarray:
    """obs (obs_dim,) or (n, obs_dim) -> float32 actions identical to the header's `_act`."""
    obs = np.asarray(obs, dtype=np.float32)
    single = obs.ndim == 1
    x = np.atleast_2d(obs)  # (n, obs_dim)
    mean = policy.obs_mean.astype(np.float32)
    std = policy.obs_std.astype(np.float32)
    with np.errstate(invalid="ignore", over="ignore"):
        x = np.where(np.isfinite(x), x, mean)
        x = (x - mean) / std
        layers = policy.layers
        for k, (w, b) in enumerate(layers):
            w = np.asarray(w, dtype=np.float32)  # (out, in)
            y = np.broadcast_to(np.asarray(b, dtype=np.float32), (x.shape[0], w.shape[0])).copy()
            for i in range(w.shape[1]):  # ascending inputs, one rounding per product and per sum
                y = y + x[:, i : i + 1] * w[None, :, i]
            # the C ReLU `x > 0 ? x : 0`: NaN (from Inf - Inf on huge finite observations) -> 0,
            # where np.maximum would carry the NaN on
            x = np.where(y > np.float32(0.0), y, np.float32(0.0)) if k < len(layers) - 1 else y
        x = np.where(np.isnan(x), np.float32(0.0), x)
        act = np.clip(x, np.float32(-1.0), np.float32(1.0)).astype(np.float32)
    return act[0] if single else act
