"""The generated policy: a plain MLP described by a PolicySpec and a flat parameter vector.

Everything downstream (hypernetwork output, checkpoint, C header, ONNX) agrees on one flat layout:
for each dense layer in order, W row-major with shape (out, in), then b with shape (out,).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import Tensor

from tenet.errors import TenetError

ACTIVATIONS = ("relu",)  # ReLU keeps the C and int8 kernels free of libm


@dataclass(frozen=True)
class PolicySpec:
    """Shape of the generated MLP: obs -> hidden... -> act (mean action; clipped at deployment)."""

    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (256, 128)  # 39-256-128-4 = 43,652 parameters for Meta-World
    activation: str = "relu"

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise TenetError(f"unknown activation '{self.activation}' (choose from {', '.join(ACTIVATIONS)})")
        if self.obs_dim <= 0 or self.act_dim <= 0 or any(h <= 0 for h in self.hidden):
            raise TenetError(f"invalid policy dimensions {self.obs_dim}-{self.hidden}-{self.act_dim}")

    def layer_shapes(self) -> list[tuple[int, int]]:
        """(out, in) of every dense layer, input to output."""
        sizes = [self.obs_dim, *self.hidden, self.act_dim]
        return [(sizes[i + 1], sizes[i]) for i in range(len(sizes) - 1)]

    @property
    def param_count(self) -> int:
        return sum(o * i + o for o, i in self.layer_shapes())

    def describe(self) -> str:
        return "-".join(str(s) for s in (self.obs_dim, *self.hidden, self.act_dim)) + f" {self.activation} MLP"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PolicySpec":
        return cls(
            obs_dim=int(d["obs_dim"]),
            act_dim=int(d["act_dim"]),
            hidden=tuple(int(h) for h in d["hidden"]),
            activation=str(d.get("activation", "relu")),
        )


def unflatten(spec: PolicySpec, flat: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split a flat (P,) parameter vector into [(W (out, in), b (out,)), ...]."""
    flat = np.asarray(flat)
    if flat.shape != (spec.param_count,):
        raise TenetError(f"expected {spec.param_count} policy parameters, got shape {flat.shape}")
    layers, offset = [], 0
    for out_dim, in_dim in spec.layer_shapes():
        w = flat[offset : offset + out_dim * in_dim].reshape(out_dim, in_dim)  # (out, in)
        offset += out_dim * in_dim
        b = flat[offset : offset + out_dim]  # (out,)
        offset += out_dim
        layers.append((w, b))
    return layers


def unflatten_torch(spec: PolicySpec, flat: Tensor) -> list[tuple[Tensor, Tensor]]:
    """Batched split: flat (T, P) -> [(W (T, out, in), b (T, out)), ...] as views, for training."""
    layers, offset = [], 0
    for out_dim, in_dim in spec.layer_shapes():
        w = flat[:, offset : offset + out_dim * in_dim].view(-1, out_dim, in_dim)  # (task, out, in)
        offset += out_dim * in_dim
        b = flat[:, offset : offset + out_dim]  # (task, out)
        offset += out_dim
        layers.append((w, b))
    return layers


def batched_forward(spec: PolicySpec, flat: Tensor, x: Tensor) -> Tensor:
    """Mean action of T generated policies on their own samples.

    flat: (T, P) parameters, one row per task; x: (T, B, obs_dim) normalised observations.
    Returns (T, B, act_dim), unclipped (the loss sees the raw mean; deployment clips).
    """
    layers = unflatten_torch(spec, flat)
    h = x
    for k, (w, b) in enumerate(layers):
        h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))  # (T, B, out)
        if k < len(layers) - 1:
            h = torch.relu(h)
    return h


def normalise(obs: np.ndarray, obs_mean: np.ndarray, obs_std: np.ndarray) -> np.ndarray:
    """Deployed normaliser: non-finite entries become the training mean, then (x - mean) / std."""
    obs = np.where(np.isfinite(obs), obs, obs_mean)
    return (obs - obs_mean) / obs_std


def reference_act(
    spec: PolicySpec, flat: np.ndarray, obs_mean: np.ndarray, obs_std: np.ndarray, obs: np.ndarray
) -> np.ndarray:
    """Float64 numpy reference of the deployed policy: the specification every backend matches."""
    obs = np.asarray(obs, dtype=np.float64)
    h = normalise(obs, obs_mean.astype(np.float64), obs_std.astype(np.float64))
    layers = unflatten(spec, np.asarray(flat, dtype=np.float64))
    for k, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if k < len(layers) - 1:
            h = np.maximum(h, 0.0)
    h = np.nan_to_num(h, nan=0.0)
    return np.clip(h, -1.0, 1.0)


class TorchPolicy(torch.nn.Module):
    """The instantiated policy in PyTorch (float32): what C, ONNX and int8 are compared against."""

    def __init__(self, spec: PolicySpec, flat: np.ndarray, obs_mean: np.ndarray, obs_std: np.ndarray):
        super().__init__()
        self.spec = spec
        self.register_buffer("obs_mean", torch.as_tensor(np.asarray(obs_mean, dtype=np.float32)))
        self.register_buffer("obs_std", torch.as_tensor(np.asarray(obs_std, dtype=np.float32)))
        self.layers = torch.nn.ModuleList()
        for w, b in unflatten(spec, np.asarray(flat, dtype=np.float32)):
            layer = torch.nn.Linear(w.shape[1], w.shape[0])
            with torch.no_grad():
                layer.weight.copy_(torch.from_numpy(w.copy()))
                layer.bias.copy_(torch.from_numpy(b.copy()))
            self.layers.append(layer)
        self.requires_grad_(False)

    def forward(self, obs: Tensor) -> Tensor:
        x = torch.where(torch.isfinite(obs), obs, self.obs_mean)
        h = (x - self.obs_mean) / self.obs_std
        for k, layer in enumerate(self.layers):
            h = layer(h)
            if k < len(self.layers) - 1:
                h = torch.relu(h)
        h = torch.nan_to_num(h, nan=0.0)
        return torch.clamp(h, -1.0, 1.0)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One observation (obs_dim,) -> action (act_dim,), for rollouts."""
        with torch.no_grad():
            return self.forward(torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0))[0].numpy()
