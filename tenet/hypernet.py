"""Projection g and hypernetwork h: text embedding -> flat parameters of the generated MLP.

theta(z) = theta_base + H(g(z)): a learned base policy plus a generated, task-specific offset
(the "learned base + generated offset" initialisation family of Beck et al. 2022). The base is
initialised like an ordinary MLP, so every sentence starts from a well-scaled network; the head H
starts small so that the offsets, which carry the task, grow from zero instead of starting as
large random perturbations that would wreck the fan-in scaling of the generated layers.

Three forms of the head H (HyperConfig.head), all starting with an offset of std offset_scale x
the base layer's init std:
- "dense": a linear map c -> P (cond_dim x P floats; 11.2 MB for MT50 at cond_dim 64). Linear in c,
  so every policy it can generate lies in one cond_dim-dimensional affine subspace of R^P.
- "lowrank": per generated layer W (out, in), both factors of a rank-r offset come from c:
  dW(c) = U(c) V(c), U(c) = A_U c + u0 (out, r), V(c) = A_V c + v0 (r, in); the bias offset is
  linear in c. The offset is bilinear in c, so the reachable policies are no longer one flat
  cond_dim subspace, and each task gets its own row and column spaces (a head that generates
  only U with a shared V would confine every task to the same r input directions), at
  cond_dim x r x (out + in) floats per layer instead of cond_dim x out x in: more conditioning
  width per byte. A layer where the factors would not be smaller (r (out + in) >= out in, e.g.
  the 4 x 128 output layer at r >= 4) is generated densely.
- "chunked" (von Oswald et al. 2020): one shared generator MLP maps [c ; e_k] to chunk k of
  head_chunk parameters, e_k a learned chunk embedding; the offset is the concatenation of the
  chunks (the last one truncated to P), times each parameter's base init std. The generator's
  bytes do not grow with P, only with the chunk length, and it is non-linear in c. The fixed
  per-parameter scale lets one generator serve layers whose init stds differ 3x (39- vs 256-wide
  inputs), as the base and the dense head rows are scaled per layer.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from tenet.errors import TenetError
from tenet.policy import PolicySpec

HEAD_DTYPES = ("float32", "float16")
HEAD_FORMS = ("dense", "lowrank", "chunked")
_FORM_KEYS = {"dense": (), "lowrank": ("head", "head_rank"),
              "chunked": ("head", "head_chunk", "chunk_embed_dim", "head_hidden")}


@dataclass(frozen=True)
class HyperConfig:
    """Sizes of g and h. The head holds the bulk of the checkpoint (dense: cond_dim x P floats)."""

    embed_dim: int  # text-encoder width (384 for all-MiniLM-L6-v2)
    cond_dim: int = 64  # width of g(z); 64 x 43,652 dense head = 11.2 MB float32, under the 16 MB budget
    proj_hidden: int = 256
    offset_scale: float = 0.1  # initial offset std relative to the base layer's init std
    log_std_min: float = -5.0
    log_std_max: float = 1.0
    head_dtype: str = "float32"  # how the head is stored: float32, or float16 for twice the cond_dim
    # in the same bytes (the trained head is rounded to float16 before the final evaluation and save)
    quantity_dim: int = 0  # width of the quantity features read from the sentence (tenet/quantities.py),
    # concatenated to z before g; 0: the text embedding alone (the paper's TeNet)
    head: str = "dense"  # form of the head: dense | lowrank | chunked (module docstring)
    head_rank: int = 16  # lowrank: rank r of each generated layer's offset
    head_chunk: int = 2048  # chunked: parameters per generator call (43,652 -> 22 chunks)
    chunk_embed_dim: int = 64  # chunked: width of each learned chunk embedding e_k
    head_hidden: int = 256  # chunked: hidden width of the shared generator MLP

    def __post_init__(self) -> None:
        if self.head_dtype not in HEAD_DTYPES:
            raise TenetError(f"head dtype must be one of {', '.join(HEAD_DTYPES)} (got {self.head_dtype!r})")
        if self.head not in HEAD_FORMS:
            raise TenetError(f"head form must be one of {', '.join(HEAD_FORMS)} (got {self.head!r})")
        for key in ("head_rank", "head_chunk", "chunk_embed_dim", "head_hidden"):
            if getattr(self, key) <= 0:
                raise TenetError(f"hypernetwork {key} must be positive (got {getattr(self, key)})")

    def to_dict(self) -> dict:
        """Only the keys of the chosen head form: a dense config (and so its checkpoint) reads exactly
        as before head forms existed."""
        d = asdict(self)
        for key in {k for keys in _FORM_KEYS.values() for k in keys} - set(_FORM_KEYS[self.head]):
            del d[key]
        return d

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
            head=str(d.get("head", "dense")),  # checkpoints before head forms: dense
            head_rank=int(d.get("head_rank", cls.head_rank)),
            head_chunk=int(d.get("head_chunk", cls.head_chunk)),
            chunk_embed_dim=int(d.get("chunk_embed_dim", cls.chunk_embed_dim)),
            head_hidden=int(d.get("head_hidden", cls.head_hidden)),
        )


def base_std(in_dim: int) -> float:
    """Std of nn.Linear's default init, uniform(+-1/sqrt(fan_in)): the scale of the base layer."""
    return (1.0 / math.sqrt(in_dim)) / math.sqrt(3.0)


class LowRankLayer(nn.Module):
    """The offset of one generated layer (out, in): factored U(c) V(c), or dense where that is no smaller."""

    def __init__(self, out_dim: int, in_dim: int, cfg: HyperConfig):
        super().__init__()
        self.out_dim, self.in_dim, self.rank = out_dim, in_dim, cfg.head_rank
        self.factored = cfg.head_rank * (out_dim + in_dim) < out_dim * in_dim
        if self.factored:
            self.u = nn.Linear(cfg.cond_dim, out_dim * cfg.head_rank)  # c -> U (out, r); its bias is u0
            self.v = nn.Linear(cfg.cond_dim, cfg.head_rank * in_dim)  # c -> V (r, in); its bias is v0
        else:
            self.w = nn.Linear(cfg.cond_dim, out_dim * in_dim, bias=False)
        self.b = nn.Linear(cfg.cond_dim, out_dim, bias=False)  # the bias offset, linear in c

    @torch.no_grad()
    def init_offsets(self, cfg: HyperConfig) -> None:
        """Offset std = offset_scale x base std. Factored: U and V entries get equal std s with
        r s^2 = target (dW_ij sums r products); u0, v0 start at zero (their gradient is V^T, U^T
        times dL/dW: non-zero from the first step)."""
        target = cfg.offset_scale * base_std(self.in_dim)
        per_c = 1.0 / math.sqrt(cfg.cond_dim)  # c is LayerNorm'd: unit-variance entries
        if self.factored:
            s = math.sqrt(target / math.sqrt(self.rank))
            for lin in (self.u, self.v):
                lin.weight.normal_(0.0, s * per_c)
                lin.bias.zero_()
        else:
            self.w.weight.normal_(0.0, target * per_c)
        self.b.weight.normal_(0.0, target * per_c)

    def forward(self, c: Tensor) -> Tensor:
        """c (T, cond_dim) -> this layer's flat offset (T, out*in + out): W row-major, then b."""
        if self.factored:
            u = self.u(c).view(-1, self.out_dim, self.rank)  # (T, out, r)
            v = self.v(c).view(-1, self.rank, self.in_dim)  # (T, r, in)
            w = torch.bmm(u, v).flatten(1)  # (T, out*in)
        else:
            w = self.w(c)  # (T, out*in)
        return torch.cat([w, self.b(c)], dim=1)


class LowRankHead(nn.Module):
    """h for head="lowrank": one LowRankLayer per generated layer, concatenated in the flat layout."""

    def __init__(self, spec: PolicySpec, cfg: HyperConfig):
        super().__init__()
        self.layers = nn.ModuleList(LowRankLayer(o, i, cfg) for o, i in spec.layer_shapes())

    def init_offsets(self, cfg: HyperConfig) -> None:
        for layer in self.layers:
            layer.init_offsets(cfg)

    def forward(self, c: Tensor) -> Tensor:
        return torch.cat([layer(c) for layer in self.layers], dim=1)  # (T, P)


class ChunkedHead(nn.Module):
    """h for head="chunked": generator([c ; e_k]) -> chunk k (head_chunk,), for every chunk k."""

    def __init__(self, spec: PolicySpec, cfg: HyperConfig):
        super().__init__()
        self.param_count, self.cond_dim = spec.param_count, cfg.cond_dim
        self.n_chunks = -(-spec.param_count // cfg.head_chunk)  # ceil: the last chunk is truncated
        self.embeddings = nn.Parameter(torch.empty(self.n_chunks, cfg.chunk_embed_dim))  # e_k
        self.hidden = nn.Linear(cfg.cond_dim + cfg.chunk_embed_dim, cfg.head_hidden)
        self.out = nn.Linear(cfg.head_hidden, cfg.head_chunk)
        # each generated parameter in units of its layer's base init std; fixed by the spec, so not saved
        scale = torch.empty(spec.param_count)
        offset = 0
        for out_dim, in_dim in spec.layer_shapes():
            n = out_dim * in_dim + out_dim
            scale[offset : offset + n] = base_std(in_dim)
            offset += n
        self.register_buffer("scale", scale, persistent=False)

    @torch.no_grad()
    def init_offsets(self, cfg: HyperConfig) -> None:
        """e_k ~ N(0, 1) like the LayerNorm'd c; the hidden layer He-initialised, so its ReLU
        outputs have unit second moment; the output layer std offset_scale / sqrt(hidden), so each
        generated parameter starts at offset_scale x its base std."""
        self.embeddings.normal_(0.0, 1.0)
        self.hidden.weight.normal_(0.0, math.sqrt(2.0 / self.hidden.in_features))
        self.hidden.bias.zero_()
        self.out.weight.normal_(0.0, cfg.offset_scale / math.sqrt(self.out.in_features))
        self.out.bias.zero_()

    def forward(self, c: Tensor) -> Tensor:
        w_c, w_e = self.hidden.weight[:, : self.cond_dim], self.hidden.weight[:, self.cond_dim :]
        # the hidden layer on [c ; e_k], split: c's part once per task, e_k's once per chunk
        h = F.linear(c, w_c).unsqueeze(1) + F.linear(self.embeddings, w_e, self.hidden.bias)  # (T, chunks, hidden)
        chunks = self.out(torch.relu(h))  # (T, chunks, head_chunk)
        return chunks.flatten(1)[:, : self.param_count] * self.scale  # (T, P), last chunk truncated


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
        if cfg.head == "dense":  # built first among the head forms' modules: the same random stream as ever
            self.head = nn.Linear(cfg.cond_dim, spec.param_count, bias=False)
        elif cfg.head == "lowrank":
            self.head = LowRankHead(spec, cfg)
        else:
            self.head = ChunkedHead(spec, cfg)
        self.log_std_head = nn.Linear(cfg.cond_dim, spec.act_dim)
        self._init_generated()

    @torch.no_grad()
    def _init_generated(self) -> None:
        """Base: uniform(+-1/sqrt(fan_in)) per layer, as nn.Linear does. Head: the offset starts at
        offset_scale x the base std, per layer (dense: rows of std offset_scale * base_std /
        sqrt(cond_dim); the other forms: their init_offsets)."""
        dense = self.cfg.head == "dense"
        offset = 0
        for out_dim, in_dim in self.spec.layer_shapes():
            bound = 1.0 / math.sqrt(in_dim)
            n = out_dim * in_dim + out_dim
            self.base[offset : offset + n].uniform_(-bound, bound)
            if dense:
                head_std = self.cfg.offset_scale * base_std(in_dim) / math.sqrt(self.cfg.cond_dim)
                self.head.weight[offset : offset + n].normal_(0.0, head_std)
            offset += n
        if not dense:
            self.head.init_offsets(self.cfg)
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
            for p in self.head.parameters():
                p.copy_(p.to(torch.float16).to(torch.float32))

    def generator_param_count(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def head_param_count(self) -> int:
        return sum(p.numel() for p in self.head.parameters())

    def head_bytes(self) -> int:
        """Bytes of the head in the checkpoint (its storage dtype)."""
        return self.head_param_count() * (2 if self.cfg.head_dtype == "float16" else 4)
