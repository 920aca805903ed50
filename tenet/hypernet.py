"""Projection g and hypernetwork h: text embedding -> flat parameters of the generated MLP.

theta(z) = theta_base + H g(z): a learned base policy plus a generated, task-specific offset
(the "learned base + generated offset" initialisation family of Beck et al. 2022). The base is
initialised like an ordinary MLP, so every sentence starts from a well-scaled network; the head H
starts small so that the offsets, which carry the task, grow from zero instead of starting as
large random perturbations that would wreck the fan-in scaling of the generated layers.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from tenet.errors import TenetError
from tenet.policy import PolicySpec

HEAD_DTYPES = ("float32", "float16")


@dataclass(frozen=True)
class HyperConfig:
    """Sizes of g and h. The head is cond_dim x P floats: the bulk of the checkpoint."""

    embed_dim: int  # text-encoder width (384 for all-MiniLM-L6-v2)
    cond_dim: int = 64  # width of g(z); 64 x 43,652 head = 11.2 MB float32, under the 16 MB budget
    proj_hidden: int = 256
    offset_scale: float = 0.1  # initial offset std relative to the base layer's init std
    log_std_min: float = -5.0
    log_std_max: float = 1.0
    head_dtype: str = "float32"  # how the head is stored: float32, or float16 for twice the cond_dim
    # in the same bytes (the trained head is rounded to float16 before the final evaluation and save)
    quantity_dim: int = 0  # width of the quantity features read from the sentence (tenet/quantities.py),
    # concatenated to z before g; 0: the text embedding alone (the paper's TeNet)

    def __post_init__(self) -> None:
        if self.head_dtype not in HEAD_DTYPES:
            raise TenetError(f"head dtype must be one of {', '.join(HEAD_DTYPES)} (got {self.head_dtype!r})")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "HyperConfig":
        return cls(
            embed_dim=int(d["embed_dim"]),
            cond_dim=int(d["cond_dim"]),
            proj_hidden=int(d["proj_hidden"]),
            offset_scale=float(d["offset_scale"]),
            log_std_min=float(d["log_std_min"]),
            log_std_max=float(d["log_std_max"]),
            head_dtype=str(d.get("head_dtype", "float32")),  # format-1 checkpoints before Dec 13 lack it
            quantity_dim=int(d.get("quantity_dim", 0)),  # checkpoints before Dec 18 have none
        )


class TeNet(nn.Module):
    """g: z -> c (projection); h: c -> (theta, log_std). log_std is only used by the BC loss."""

    def __init__(self, spec: PolicySpec, cfg: HyperConfig):
        super().__init__()
        self.spec, self.cfg = spec, cfg
        self.projection = nn.Sequential(
            nn.Linear(cfg.embed_dim + cfg.quantity_dim, cfg.proj_hidden),
            nn.ReLU(),
            nn.Linear(cfg.proj_hidden, cfg.cond_dim),
            nn.LayerNorm(cfg.cond_dim),  # unit-scale conditioning whatever the encoder's norm
        )
        self.base = nn.Parameter(torch.zeros(spec.param_count))
        self.head = nn.Linear(cfg.cond_dim, spec.param_count, bias=False)
        self.log_std_head = nn.Linear(cfg.cond_dim, spec.act_dim)
        self._init_generated()

    @torch.no_grad()
    def _init_generated(self) -> None:
        """Base: uniform(+-1/sqrt(fan_in)) per layer, as nn.Linear does. Head rows of a layer get
        std = offset_scale * base_std / sqrt(cond_dim), so the offset is offset_scale x base std."""
        offset = 0
        for out_dim, in_dim in self.spec.layer_shapes():
            bound = 1.0 / math.sqrt(in_dim)
            n = out_dim * in_dim + out_dim
            self.base[offset : offset + n].uniform_(-bound, bound)
            head_std = self.cfg.offset_scale * (bound / math.sqrt(3.0)) / math.sqrt(self.cfg.cond_dim)
            self.head.weight[offset : offset + n].normal_(0.0, head_std)
            offset += n
        nn.init.zeros_(self.log_std_head.weight)
        nn.init.constant_(self.log_std_head.bias, -1.0)

    def condition(self, z: Tensor, q: Tensor | None = None) -> Tensor:
        """g: z (T, embed_dim) and the quantity features q (T, quantity_dim) -> c (T, cond_dim)."""
        if self.cfg.quantity_dim:
            if q is None or q.shape[-1] != self.cfg.quantity_dim:
                raise TenetError(f"this hypernetwork reads {self.cfg.quantity_dim} quantity features beside the "
                                 f"text embedding; none or the wrong number were given")
            z = torch.cat([z, q], dim=-1)  # (T, embed_dim + quantity_dim)
        return self.projection(z)

    def forward(self, z: Tensor, q: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """z (T, embed_dim) [+ q (T, quantity_dim)] -> theta (T, P), log_std (T, act_dim). One call per
        task, not per sample."""
        return self.generate(self.condition(z, q))

    def generate(self, c: Tensor) -> tuple[Tensor, Tensor]:
        """h: c (T, cond_dim) -> theta (T, P), log_std (T, act_dim)."""
        theta = self.base + self.head(c)  # (T, P)
        log_std = self.log_std_head(c).clamp(self.cfg.log_std_min, self.cfg.log_std_max)  # (T, act)
        return theta, log_std

    @torch.no_grad()
    def round_head_to_storage(self) -> None:
        """Make the head exactly what its storage dtype will keep, so saved == evaluated."""
        if self.cfg.head_dtype == "float16":
            self.head.weight.copy_(self.head.weight.to(torch.float16).to(torch.float32))

    def generator_param_count(self) -> int:
        return sum(p.numel() for p in self.parameters())
