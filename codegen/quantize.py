"""int8 post-training quantisation of one concrete policy, and its bit-exact numpy reference.

The arithmetic is the one of runtime_c/tenet_s8.h (read its top comment: it is the manual);
`QuantizedPolicy.forward` below does the very same integer and float32 operations in numpy, so the
C header and this module agree bit for bit (tests/test_int8.py checks it through cffi).

Scheme (TFLM/CMSIS-NN symmetric int8, every zero point 0):
  * input: one step per observation entry, s_in[i] = max(max|normalised calibration obs[:, i]|,
    INPUT_FLOOR std) / 127, the normaliser folded into one float32 multiplier per entry, mul =
    1 / (std * s_in); t = (v - mean) * mul in float32 (v = obs, or mean if obs is not finite),
    clamped to [-127, 127], rounded half away from zero by truncation plus an exact remainder
    test. The steps are folded into the first layer's weights (W0[o, i] * s_in[i]), so its
    integer input has scale 1 and the kernels need nothing new;
  * weights: per output channel, scale s_w[o] = max|W[o, :]| / 127, integers in [-127, 127]
    chosen by _gptq_round (rounding error fed forward onto the inputs not yet rounded, on the
    calibration inputs); rows zero-padded to a multiple of 4 inputs (the SMLAD loop reads four
    weights per word) and emitted in the interleaved layout of tenet_s8.h (`interleaved`;
    QuantLayer.w stays (out, row));
  * activations: hidden scales s_h = max(ReLU output over the calibration states) / 127 (the max,
    not a percentile: measured, clipping is not where the error comes from), values in [0, 127];
  * biases: int32 at scale s_x * s_w[o], bias-corrected (the mean output shift the quantised
    layer shows on the calibration states is added back), clipped so that |b| + 127 sum|q| <
    2^31: |acc| < 2^31 for EVERY input, whatever the order of the sum (the int32 proof);
  * requantisation, the one rounding rule (round half up, a single 64-bit product and shift):
        y = acc <= 0 ? 0 : min(127, (acc * mult + 2^(shift-1)) >> shift)
    with mult in [2^30, 2^31) (smaller only for multipliers below 2^-32) and shift in [1, 62],
    mult * 2^-shift the real multiplier s_x * s_w[o] / s_y rounded to 31 significant bits
    (`_requant` here, tenet_requant_relu_s8 and its vector form in C);
  * output: act = clip(float32(acc) * float32(s_x * s_w[o]), -1, 1).

Calibration: states of the instructed task, i.e. the task of the sentence's nearest training
description, from the local expert dataset (CALIBRATION_EPISODES episodes, CALIBRATION_SEED;
tenet.codegen.calibration fetches them). A caller may pass its own observations instead
(`quantize_supplied`), e.g. for a checkpoint whose suite has no expert. This module is numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from tenet.errors import TenetError

if TYPE_CHECKING:  # for annotations only: instantiate imports torch, this module is numpy only
    from tenet.codegen.instantiate import ConcretePolicy

CALIBRATION_EPISODES = 10  # expert episodes of the instructed task (reach-v3: ~600 states)
CALIBRATION_SEED = 0
ROW_ALIGN = 4  # weight rows padded to a multiple of 4 inputs (one 32-bit word per SMLAD pair)
QMAX = 127
INT32_MAX = 2**31 - 1
WEIGHT_ROUNDING = "gptq"  # "gptq" (error feedback on the calibration inputs) or "nearest"
GPTQ_DAMP = 0.01  # diagonal damping of the input Hessian, relative to its mean diagonal
BIAS_CORRECTION = True
INPUT_MARGIN = 1.0  # input range = max(margin * calibration max, floor), in training std units
INPUT_FLOOR = 2.0
ROUNDING_RULE = ("requantise: y = acc <= 0 ? 0 : min(127, (acc * mult + 2^(shift-1)) >> shift), "
                 "64-bit, round half up; input: round half away from zero")


def padded(n: int) -> int:
    return (n + ROW_ALIGN - 1) // ROW_ALIGN * ROW_ALIGN


def interleaved(w: np.ndarray) -> np.ndarray:
    """(n_out, row) weights -> the header's flat INTERLEAVED LAYOUT (runtime_c/tenet_s8.h), an
    array (row/4, n_out, 4): W[o][i] at 4*n_out*(i//4) + 4*o + i%4. One group of 4 inputs for
    16 consecutive outputs is then one 64-byte vector for vpdpbusd, and one output's weights
    are 32-bit words (one SMLAD pair each) 4*n_out bytes apart."""
    n_out, row = w.shape
    return np.ascontiguousarray(w.reshape(n_out, row // ROW_ALIGN, ROW_ALIGN).transpose(1, 0, 2)).reshape(-1)


@dataclass(frozen=True)
class QuantLayer:
    """One dense layer in int8: weights (out, row) zero-padded, int32 bias, and either the
    requantisation constants (hidden, ReLU) or the float32 dequantisation scales (output)."""

    w: np.ndarray  # (out, row) int8
    b: np.ndarray  # (out,) int32
    n_in: int
    in_scale: float  # scale of this layer's int8 input
    w_scale: np.ndarray  # (out,) float64
    mult: np.ndarray | None = None  # (out,) int32, hidden layers
    shift: np.ndarray | None = None  # (out,) uint8, hidden layers
    out_scale: float | None = None  # scale of the int8 output, hidden layers
    deq: np.ndarray | None = None  # (out,) float32, output layer: act = acc * deq
    bias_clipped: int = 0  # channels whose bias had to be clipped to keep |acc| < 2^31

    @property
    def n_out(self) -> int:
        return int(self.w.shape[0])

    @property
    def row(self) -> int:
        return int(self.w.shape[1])

    @property
    def relu(self) -> bool:
        return self.mult is not None


@dataclass(frozen=True)
class QuantizedPolicy:
    """The int8 policy: input quantiser, integer layers, output dequantiser, and where the
    activation scales came from."""

    policy: ConcretePolicy
    in_mean: np.ndarray  # (obs_dim,) float32
    in_mul: np.ndarray  # (obs_dim,) float32
    layers: list[QuantLayer]
    calibration: str  # one line: what the scales were calibrated on
    n_calibration: int
    in_scales: np.ndarray | None = None  # (obs_dim,) input step per entry, normalised units
    extras: dict = field(default_factory=dict)

    def quantize_input(self, obs: np.ndarray) -> np.ndarray:
        """(n, obs_dim) raw observations -> (n, row0) int32 in [-127, 127], padding 0 (tenet_quantize_input_s8)."""
        obs = np.asarray(obs, dtype=np.float32)
        obs = obs.reshape(-1, self.in_mean.shape[0])
        v = np.where(np.isfinite(obs), obs, self.in_mean).astype(np.float32)
        with np.errstate(over="ignore", invalid="ignore"):
            t = (v - self.in_mean).astype(np.float32)  # float32 subtract, may overflow to +-Inf
            t = (t * self.in_mul).astype(np.float32)  # float32 multiply
        t = np.minimum(np.maximum(t, np.float32(-QMAX)), np.float32(QMAX)).astype(np.float32)
        r = np.trunc(t).astype(np.int32)
        f = (t - r.astype(np.float32)).astype(np.float32)  # exact: |t| < 128
        r = r + (f >= np.float32(0.5)).astype(np.int32) - (f <= np.float32(-0.5)).astype(np.int32)
        x = np.zeros((obs.shape[0], self.layers[0].row if self.layers else padded(obs.shape[1])), dtype=np.int32)
        x[:, : obs.shape[1]] = r
        return x

    def forward(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Every intermediate of the C kernel: x, h0, h1, ... (int32 values of the int8 tensors),
        acc (int32 of the output layer) and act (float32), for (n, obs_dim) observations."""
        out: dict[str, np.ndarray] = {}
        h = self.quantize_input(obs)
        out["x"] = h
        for k, layer in enumerate(self.layers):
            acc = h.astype(np.int64) @ layer.w.astype(np.int64).T + layer.b.astype(np.int64)
            if np.abs(acc).max(initial=0) > INT32_MAX:  # impossible by construction; say so if it is not
                raise AssertionError("int32 accumulator overflow in the int8 reference")
            if layer.relu:
                y = _requant(acc, layer.mult, layer.shift)
                nxt = np.zeros((h.shape[0], padded(layer.n_out)), dtype=np.int32)
                nxt[:, : layer.n_out] = y
                h = nxt
                out[f"h{k}"] = y.astype(np.int32)
            else:
                out["acc"] = acc.astype(np.int32)
                v = (acc.astype(np.int32).astype(np.float32) * layer.deq).astype(np.float32)
                out["act"] = np.minimum(np.maximum(v, np.float32(-1.0)), np.float32(1.0)).astype(np.float32)
        return out

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Bit-exact twin of the header's <name>_act: (obs_dim,) -> (act_dim,), (n, obs_dim) -> (n, act_dim)."""
        obs = np.asarray(obs)
        a = self.forward(obs)["act"]
        return a[0] if obs.ndim == 1 else a

    __call__ = act

    @property
    def weight_bytes(self) -> int:
        return _weight_bytes_of([(l.n_out, l.row, l.relu) for l in self.layers], self.in_mean.shape[0])


def _weight_bytes_of(shapes: list[tuple[int, int, bool]], obs_dim: int) -> int:
    """int8 weights + int32 biases + requantisation constants (int32 mult, uint8 shift per hidden
    channel; float32 output scales; float32 input multipliers)."""
    total = 4 * obs_dim  # input multipliers (the normaliser's mean is counted with it elsewhere)
    for n_out, row, relu in shapes:
        total += n_out * row + 4 * n_out
        total += 5 * n_out if relu else 4 * n_out
    return total


def weight_bytes(policy) -> int:
    """Bytes of int8 weights, biases and requantisation constants a header stores (no calibration needed)."""
    spec = policy.spec
    sizes = [spec.obs_dim, *spec.hidden, spec.act_dim]
    shapes = [(sizes[k + 1], padded(sizes[k]), k + 1 < len(sizes) - 1) for k in range(len(sizes) - 1)]
    return _weight_bytes_of(shapes, spec.obs_dim)


# ------------------------------------------------------------------------------------------------
# Quantisation


def multiplier_shift(m: float) -> tuple[int, int]:
    """Real m > 0 -> (mult, shift) with mult * 2^-shift = m rounded to 31 significant bits,
    mult in [2^30, 2^31), shift in [1, 62]; tiny m keep shift 62 and a smaller mult."""
    if not (m > 0 and math.isfinite(m)):
        raise TenetError(f"cannot requantise: multiplier {m!r} is not a positive finite number")
    frac, exp = math.frexp(m)  # m = frac * 2^exp, frac in [0.5, 1)
    mult = int(round(frac * 2**31))
    shift = 31 - exp
    if mult == 2**31:
        mult //= 2
        shift -= 1
    if shift > 62:
        mult = int(round(m * 2.0**62))
        shift = 62
    if shift < 1:
        raise TenetError(f"cannot requantise: multiplier {m:.3g} is too large (activation scales out of range)")
    return mult, shift


def _channel_scales(w: np.ndarray) -> np.ndarray:
    amax = np.abs(w).max(axis=1)
    return np.where(amax > 0, amax / QMAX, 1.0)


def _gptq_round(w: np.ndarray, s_w: np.ndarray, x: np.ndarray, damp: float) -> np.ndarray:
    """Integer weights q (out, in) for W ~ q * s_w that keep the layer's output on the calibration
    inputs x (n, in) close: input columns are rounded one at a time and each rounding error is
    pushed onto the columns not yet rounded through the inverse of H = x^T x / n (the OBQ/GPTQ
    update, Frantar et al. 2022), so it is cancelled where the data live. damp * mean(diag H) on
    the diagonal keeps H invertible (dead or constant inputs) and the update tame."""
    n_in = w.shape[1]
    hess = x.T @ x / max(x.shape[0], 1)
    diag = np.diag(hess).copy()
    dead = diag <= 0
    hess[dead, dead] = 1.0
    hess += np.eye(n_in) * damp * float(np.mean(np.diag(hess)))
    # upper Cholesky factor of H^-1: row i gives the update of the columns after i
    u = np.linalg.cholesky(np.linalg.inv(hess)).T
    work = w.copy()
    q = np.zeros_like(w)
    for i in range(n_in):
        col = np.clip(np.rint(work[:, i] / s_w), -QMAX, QMAX)
        q[:, i] = col
        err = (work[:, i] - col * s_w) / u[i, i]
        work[:, i + 1:] -= np.outer(err, u[i, i + 1:])
    return q


def _requant(acc: np.ndarray, mult: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """The rounding rule (int64 arrays): acc <= 0 ? 0 : min(127, (acc * mult + 2^(shift-1)) >> shift)."""
    mult = mult.astype(np.int64)
    shift = shift.astype(np.int64)
    half = np.left_shift(np.int64(1), shift - 1)
    pos = np.maximum(acc, 0)  # acc <= 0 gives 0 below anyway; keeps the product >= 0
    y = np.right_shift(pos * mult + half, shift)
    return np.where(acc > 0, np.minimum(y, QMAX), 0)


def _input_scales(h: np.ndarray) -> np.ndarray:
    """Per observation entry: the step of its int8 code in normalised units (range / 127). The
    range is the entry's largest |normalised value| on the calibration states, times
    INPUT_MARGIN, and at least INPUT_FLOOR standard deviations of the training data, so states a
    little outside the calibration episodes (another goal, a perturbed arm) are not clamped."""
    amax = np.abs(h).max(axis=0) * INPUT_MARGIN
    return np.maximum(amax, INPUT_FLOOR) / QMAX


def quantize(policy, calibration: np.ndarray, description: str = "given observations") -> QuantizedPolicy:
    """Quantise `policy` with activation scales calibrated on `calibration` (n, obs_dim) raw observations.

    Layer by layer, on the calibration states pushed through the integer layers already built:
    weights rounded by _gptq_round (per-channel scales max|W[o]| / 127, as plain rounding), and
    each bias corrected by the mean difference between the float layer on the float inputs and
    the quantised layer on the quantised inputs (bias correction, Nagel et al. 2019), so the
    rounding errors do not add up to a systematic offset. The first layer folds the per-entry
    input scales into its weights (the input step is float anyway), so every observation entry
    gets a step fitted to its own range while the hidden layers stay integer-only."""
    spec = policy.spec
    calib = np.asarray(calibration, dtype=np.float32)
    if calib.ndim != 2 or calib.shape[1] != spec.obs_dim or calib.shape[0] == 0:
        raise TenetError(f"calibration data cannot be obtained: expected observations of shape (n, {spec.obs_dim}), "
                         f"got {calib.shape}")
    mean = np.asarray(policy.obs_mean, dtype=np.float32)
    std = np.asarray(policy.obs_std, dtype=np.float32)
    calib = np.where(np.isfinite(calib), calib, mean)
    h = (calib.astype(np.float64) - mean) / std.astype(np.float64)  # (n, obs_dim) normalised, float path
    s_in = _input_scales(h)  # (obs_dim,) per-entry input steps
    in_mul = (1.0 / (std.astype(np.float64) * s_in)).astype(np.float32)
    if not np.all(np.isfinite(in_mul)) or not np.all(in_mul > 0):
        raise TenetError("cannot quantise the input: the normaliser gives non-finite multipliers")
    probe = QuantizedPolicy(policy=policy, in_mean=mean, in_mul=in_mul, layers=[], calibration="", n_calibration=0)
    xi = probe.quantize_input(calib)[:, : spec.obs_dim].astype(np.int64)  # exact int8 codes of the header
    xq = xi * s_in  # their values, normalised units

    layers: list[QuantLayer] = []
    float_layers = policy.layers
    s_x = 1.0  # scale of the integer input of the current layer (layer 0: folded into its weights)
    for k, (w, b) in enumerate(float_layers):
        w = np.asarray(w, dtype=np.float64)  # (out, in)
        b = np.asarray(b, dtype=np.float64)
        n_out, n_in = w.shape
        last = k == len(float_layers) - 1
        y_float = h @ w.T + b  # float layer on float inputs: the target
        wf = w * s_in[None, :] if k == 0 else w  # weights acting on the integer codes (times s_x)
        s_w = _channel_scales(wf)
        q = _gptq_round(wf, s_w, xi.astype(np.float64), GPTQ_DAMP) if WEIGHT_ROUNDING == "gptq" else \
            np.clip(np.rint(wf / s_w[:, None]), -QMAX, QMAX)
        qw = q.astype(np.int8)
        y_quant = (xi.astype(np.float64) @ q.T) * (s_x * s_w) + b
        b_corr = b + (y_float - y_quant).mean(axis=0) if BIAS_CORRECTION else b
        w_pad = np.zeros((n_out, padded(n_in)), dtype=np.int8)
        w_pad[:, :n_in] = qw
        # bias at the accumulator's scale, clipped so that no input can overflow int32
        bound = INT32_MAX - QMAX * np.abs(qw.astype(np.int64)).sum(axis=1)
        qb_real = np.rint(b_corr / (s_x * s_w))
        qb = np.clip(qb_real, -bound, bound).astype(np.int64)
        clipped = int(np.count_nonzero(qb != qb_real))
        acc = xi @ qw.astype(np.int64).T + qb  # the integer layer on the calibration codes
        if last:
            deq = (s_x * s_w).astype(np.float32)
            layers.append(QuantLayer(w=w_pad, b=qb.astype(np.int32), n_in=n_in, in_scale=s_x, w_scale=s_w,
                                     deq=deq, bias_clipped=clipped))
        else:
            h = np.maximum(y_float, 0.0)
            hmax = float(h.max())
            s_y = hmax / QMAX if hmax > 0 else 1.0
            pairs = [multiplier_shift(s_x * sw / s_y) for sw in s_w]
            mult = np.array([p[0] for p in pairs], dtype=np.int32)
            shift = np.array([p[1] for p in pairs], dtype=np.uint8)
            layers.append(QuantLayer(w=w_pad, b=qb.astype(np.int32), n_in=n_in, in_scale=s_x, w_scale=s_w,
                                     mult=mult, shift=shift, out_scale=s_y, bias_clipped=clipped))
            xi = _requant(acc, mult, shift)
            s_x = s_y
    return QuantizedPolicy(policy=policy, in_mean=mean, in_mul=in_mul, layers=layers,
                           calibration=description, n_calibration=int(calib.shape[0]), in_scales=s_in)


def quantize_supplied(policy: ConcretePolicy, calibration: np.ndarray) -> QuantizedPolicy:
    """Quantise on observations the caller supplies (the header says so)."""
    obs = np.asarray(calibration, dtype=np.float32)
    return quantize(policy, obs, f"{obs.shape[0] if obs.ndim == 2 else '?'} caller-supplied observations")


def concrete_policy(policy: ConcretePolicy | QuantizedPolicy) -> ConcretePolicy:
    """The float policy behind `policy`: a QuantizedPolicy's own, or the ConcretePolicy itself."""
    return policy.policy if isinstance(policy, QuantizedPolicy) else policy
