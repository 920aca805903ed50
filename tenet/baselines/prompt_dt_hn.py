"""Prompt-DT-HN: the paper's trajectory-conditioned hypernetwork baseline.

The prompt (the same 5 expert steps of the task as Prompt-DT's, prompt_dt.py) is embedded with
Prompt-DT's step embeddings, read by a small causal GPT-2 (3 layers, 1 head, 128 wide: Prompt-DT's
default backbone) and mean-pooled over its valid tokens into z (128,). TeNet's own hypernetwork
(tenet.hypernet.TeNet: projection g, learned base + dense generated offset) takes z where TeNet
takes the sentence embedding and generates the weights of the same 39-256-128-4 ReLU MLP policy
(tenet.policy), which then maps each observation to an action on its own: the prompt is encoded
once per episode, not per step. Trained by regressing the expert label action (MSE on the
generated policy's mean action, batched by task as tenet/train.py does, one prompt per task per
step).

Size on MT10 (39-d obs, 4-d actions, 500-step timestep table), cond_dim 96:

    ======================================  =========
    part                                    params
    ======================================  =========
    prompt step embeddings + LayerNorm      70,272
    GPT-2 encoder (3 x 1 head x 128)        595,200
    hypernetwork: projection g              57,888
    hypernetwork: base theta_0              43,652
    hypernetwork: dense head (96 x 43,652)  4,190,592
    hypernetwork: log-std head              388
    total                                   4,957,992   (paper: 5M)
    ======================================  =========

The deployed policy is the generated MLP (43,652 parameters, a TeNet policy: it exports to C).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from tenet.baselines.dt import LIMITS, Prompt, StepEmbedding, attention_mask, backbone
from tenet.errors import TenetError
from tenet.hypernet import HyperConfig, TeNet
from tenet.policy import PolicySpec

COND_DIM = 96  # 96 x 43,652 dense head: 4.19M of the ~5M


@dataclass(frozen=True)
class HNConfig:
    """Shapes of Prompt-DT-HN: the prompt encoder, and the hypernetwork and policy it feeds."""

    obs_dim: int
    act_dim: int
    max_ep_len: int
    prompt_steps: int = 5
    prompt_episodes: int = 1
    n_layer: int = 3
    n_head: int = 1
    n_embd: int = 128
    dropout: float = 0.1
    hidden: tuple[int, ...] = (256, 128)  # the generated policy: TeNet's 39-256-128-4
    cond_dim: int = COND_DIM

    def __post_init__(self) -> None:
        for key in ("obs_dim", "act_dim", "max_ep_len", "prompt_steps", "prompt_episodes", "n_layer", "n_head",
                    "n_embd"):
            value, top = getattr(self, key), LIMITS[key]
            if not (isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= top):
                raise TenetError(f"{key} must be an integer in 1..{top} (got {value!r})")
        if self.n_embd % self.n_head:
            raise TenetError(f"n_embd {self.n_embd} is not a multiple of n_head {self.n_head}")
        if not (isinstance(self.cond_dim, int) and 1 <= self.cond_dim <= 4096):
            raise TenetError(f"cond_dim must be an integer in 1..4096 (got {self.cond_dim!r})")
        if not (self.hidden and len(self.hidden) <= 8 and all(isinstance(h, int) and 1 <= h <= 4096
                                                               for h in self.hidden)):
            raise TenetError(f"hidden must be 1..8 layer widths in 1..4096 (got {self.hidden!r})")
        if not (isinstance(self.dropout, float) and 0.0 <= self.dropout < 1.0):
            raise TenetError(f"dropout must be in [0, 1) (got {self.dropout!r})")

    @property
    def prompt_len(self) -> int:
        return self.prompt_steps * self.prompt_episodes

    @property
    def spec(self) -> PolicySpec:
        return PolicySpec(obs_dim=self.obs_dim, act_dim=self.act_dim, hidden=self.hidden)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "HNConfig":
        keys = ("obs_dim", "act_dim", "max_ep_len", "prompt_steps", "prompt_episodes", "n_layer", "n_head", "n_embd",
                "dropout", "hidden", "cond_dim")
        if not isinstance(d, dict) or any(k not in d for k in keys):
            raise TenetError("model config lacks one of " + ", ".join(keys))
        hidden = d["hidden"]
        if not isinstance(hidden, list):
            raise TenetError("hidden must be a list of layer widths")
        dropout = d["dropout"]
        return cls(**{k: d[k] for k in keys if k not in ("hidden", "dropout")}, hidden=tuple(hidden),
                   dropout=float(dropout) if isinstance(dropout, (int, float)) and not isinstance(dropout, bool)
                   else dropout)


class PromptDTHN(nn.Module):
    """prompt -> z (pooled encoder) -> TeNet hypernetwork -> flat policy parameters theta."""

    def __init__(self, cfg: HNConfig):
        super().__init__()
        self.cfg = cfg
        self.prompt_embed = StepEmbedding(cfg.obs_dim, cfg.act_dim, cfg.max_ep_len, cfg.n_embd)
        self.embed_ln = nn.LayerNorm(cfg.n_embd)
        self.gpt = backbone(cfg.n_layer, cfg.n_head, cfg.n_embd, cfg.dropout, 3 * cfg.prompt_len)
        # offset_scale and the rest as TeNet's defaults: the generated policy starts as a plain MLP
        self.hyper = TeNet(cfg.spec, HyperConfig(embed_dim=cfg.n_embd, cond_dim=cfg.cond_dim))

    @property
    def spec(self) -> PolicySpec:
        return self.cfg.spec

    def encode(self, prompt: Prompt) -> Tensor:
        """prompt (B, P, .) -> z (B, n_embd): the encoder's last hidden states, mean over valid tokens."""
        tokens = self.embed_ln(self.prompt_embed(prompt.rtg, prompt.obs, prompt.act, prompt.timesteps))  # (B, 3P, h)
        valid = prompt.mask.repeat_interleave(3, dim=1)  # (B, 3P)
        hidden = self.gpt(inputs_embeds=tokens, attention_mask=None if bool(valid.all())
                          else attention_mask(valid)).last_hidden_state
        weight = valid.unsqueeze(-1).to(hidden.dtype)  # (B, 3P, 1)
        return (hidden * weight).sum(1) / weight.sum(1).clamp_min(1.0)

    def forward(self, prompt: Prompt) -> Tensor:
        """prompt -> theta (B, P_policy): one generated policy per prompt."""
        theta, _ = self.hyper(self.encode(prompt))
        return theta

    @torch.no_grad()
    def instantiate(self, prompt: Prompt) -> Tensor:
        return self.forward(prompt)
