"""Decision Transformer (Chen et al. 2021): offline RL as sequence modelling, the paper's DT baseline.

Each step t of an episode is three tokens, (return-to-go R_t, state s_t, action a_t), each a linear
embedding of its value plus a learned embedding of the timestep t (the only position signal: the
backbone's own positional table is switched off, as DT does, so a context shorter than K at the
start of an episode means exactly what the same steps mean inside a longer one). A causal
transformer (`transformers.GPT2Model`, built from a config in code, never downloaded) reads the
last K = 20 steps, 3K tokens, and the action a_t is read off the hidden state of the s_t token: it
sees R_<=t, s_<=t and a_<t, never a_t itself. The action head is linear + tanh, so actions lie in
the suites' range [-1, 1]; training regresses the expert's clean label action (MSE), while the
action tokens in the context are the actions the demonstrator executed (they differ under DART).

Prompt-DT (prompt_dt.py) prepends a prompt of a few expert steps of the task with its own
embeddings; this module's `DTConfig.prompt_steps` is 0 for plain DT.

Sizes (`SIZES`, `--size`), the backbone's `GPT2Config(n_layer, n_head, n_embd)`; n_inner = 4 n_embd,
ReLU (DT's choice), dropout 0.1, vocab_size 1 (inputs are embeddings), no positional table.
Parameter counts for MT10 (39-d observations, 4-d actions, 500-step timestep table), all of them
used in a forward pass:

    ====  =======  ======  ======  ===========  ================  =============  ===========
    size  n_layer  n_head  n_embd  GPT2Model    DT (total)        Prompt-DT      paper
    ====  =======  ======  ======  ===========  ================  =============  ===========
    s     4        1       128     793,472      864,260           934,276        1M
    m     7        4       256     5,529,088    5,670,660         5,810,692      6M
    l     12       8       512     37,830,144   38,113,284        38,393,348     39M
    ====  =======  ======  ======  ===========  ================  =============  ===========

(tests/test_baselines.py recomputes these.) Why S has 4 layers where Prompt-DT's default has 3
(n_head 1, n_embd 128): the paper's 1M for that default counts the parameters of Prompt-DT's code,
which keeps an unused 1024 x 128 GPT-2 position table and a 1000-step timestep table; with neither
the 3-layer Prompt-DT has 736,004 live parameters (-26%), and a controller's size should count what runs.
The 4-layer S matches the paper's size with live parameters; `--n-layer 3` gives Prompt-DT's
default backbone.

Returns-to-go come from the rewards stored in the Minari dataset (data.py); they are divided by
`rtg_scale` (the largest |episode return| in the training demos) before the embedding.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn
from transformers import GPT2Config, GPT2Model

from tenet.errors import TenetError

CONTEXT = 20  # K: DT's and Prompt-DT's context for these benchmarks
SIZES = {"s": (4, 1, 128), "m": (7, 4, 256), "l": (12, 8, 512)}  # (n_layer, n_head, n_embd), table above
PAPER_SIZES = {"s": 1_000_000, "m": 6_000_000, "l": 39_000_000}  # the paper's Prompt-DT-S/M/L
LIMITS = {"n_layer": 64, "n_head": 64, "n_embd": 4096, "context": 1000, "max_ep_len": 100_000,
          "prompt_steps": 1000, "prompt_episodes": 16, "obs_dim": 100_000, "act_dim": 10_000}
"""What a config (or a checkpoint's config) may ask for: a damaged file cannot make us build a giant."""


@dataclass(frozen=True)
class DTConfig:
    """Shapes of a DT / Prompt-DT. prompt_steps x prompt_episodes prompt steps (0: plain DT)."""

    obs_dim: int
    act_dim: int
    max_ep_len: int  # rows of the timestep embedding: the suite's horizon (Meta-World 500, locomotion 200)
    context: int = CONTEXT
    n_layer: int = SIZES["s"][0]
    n_head: int = SIZES["s"][1]
    n_embd: int = SIZES["s"][2]
    dropout: float = 0.1  # DT's and Prompt-DT's dropout on embeddings, attention and residuals
    prompt_steps: int = 0  # Prompt-DT: steps per prompt episode (its default 5)
    prompt_episodes: int = 0  # Prompt-DT: prompt episodes (its default 1)

    def __post_init__(self) -> None:
        for key, top in LIMITS.items():
            value = getattr(self, key)
            low = 0 if key.startswith("prompt") else 1
            if not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= top):
                raise TenetError(f"{key} must be an integer in {low}..{top} (got {value!r})")
        if self.n_embd % self.n_head:
            raise TenetError(f"n_embd {self.n_embd} is not a multiple of n_head {self.n_head}")
        if (self.prompt_steps == 0) != (self.prompt_episodes == 0):
            raise TenetError("prompt_steps and prompt_episodes are both 0 (DT) or both positive (Prompt-DT)")
        if not (isinstance(self.dropout, float) and 0.0 <= self.dropout < 1.0):
            raise TenetError(f"dropout must be in [0, 1) (got {self.dropout!r})")

    @property
    def prompt_len(self) -> int:
        return self.prompt_steps * self.prompt_episodes

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "DTConfig":
        keys = ("obs_dim", "act_dim", "max_ep_len", "context", "n_layer", "n_head", "n_embd", "prompt_steps",
                "prompt_episodes")
        if not isinstance(d, dict) or any(k not in d for k in (*keys, "dropout")):
            raise TenetError("model config lacks one of " + ", ".join((*keys, "dropout")))
        dropout = d["dropout"]
        return cls(**{k: d[k] for k in keys},
                   dropout=float(dropout) if isinstance(dropout, (int, float)) and not isinstance(dropout, bool)
                   else dropout)


def gpt2_config(n_layer: int, n_head: int, n_embd: int, dropout: float, tokens: int) -> GPT2Config:
    """The backbone's config: inputs are embeddings (vocab 1), ReLU MLPs of 4 n_embd as DT."""
    return GPT2Config(vocab_size=1, n_positions=tokens, n_embd=n_embd, n_layer=n_layer, n_head=n_head,
                      n_inner=4 * n_embd, activation_function="relu", resid_pdrop=dropout, embd_pdrop=dropout,
                      attn_pdrop=dropout, bos_token_id=0, eos_token_id=0, use_cache=False)


class NoPositions(nn.Module):
    """Stands in for GPT-2's position table: adds nothing (timesteps are embedded instead, as in DT)."""

    def forward(self, position_ids: Tensor) -> Tensor:
        return position_ids.new_zeros((), dtype=torch.float32)


def backbone(n_layer: int, n_head: int, n_embd: int, dropout: float, tokens: int) -> GPT2Model:
    gpt = GPT2Model(gpt2_config(n_layer, n_head, n_embd, dropout, tokens))
    gpt.wpe = NoPositions()  # no parameters: not saved, not counted
    return gpt


class StepEmbedding(nn.Module):
    """(R_t, s_t, a_t, t) of T steps -> 3T tokens R_1 s_1 a_1 R_2 ..., each plus t's embedding."""

    def __init__(self, obs_dim: int, act_dim: int, max_ep_len: int, n_embd: int):
        super().__init__()
        self.max_ep_len = max_ep_len
        self.timestep = nn.Embedding(max_ep_len, n_embd)
        self.ret = nn.Linear(1, n_embd)
        self.state = nn.Linear(obs_dim, n_embd)
        self.action = nn.Linear(act_dim, n_embd)

    def forward(self, rtg: Tensor, obs: Tensor, act: Tensor, timesteps: Tensor) -> Tensor:
        """rtg (B, T, 1), obs (B, T, obs_dim), act (B, T, act_dim), timesteps (B, T) -> (B, 3T, n_embd)."""
        time = self.timestep(timesteps.clamp(0, self.max_ep_len - 1))  # (B, T, n_embd)
        tokens = torch.stack([self.ret(rtg) + time, self.state(obs) + time, self.action(act) + time], dim=2)
        return tokens.flatten(1, 2)  # (B, T, 3, n_embd) -> (B, 3T, n_embd), step-major


def attention_mask(valid: Tensor) -> Tensor:
    """valid (B, L) bool per token -> additive mask (B, 1, L, L): causal, padded keys hidden.

    A padded query still sees itself, so no row is fully masked (a fully masked row gives NaN in
    attention, which would reach the valid tokens through the next layer's values)."""
    length = valid.shape[1]
    causal = torch.ones(length, length, dtype=torch.bool, device=valid.device).tril()
    eye = torch.eye(length, dtype=torch.bool, device=valid.device)
    allowed = causal & (valid[:, None, :] | eye)  # (B, L queries, L keys)
    mask = torch.zeros(allowed.shape, dtype=torch.float32, device=valid.device)
    return mask.masked_fill(~allowed, torch.finfo(torch.float32).min).unsqueeze(1)


@dataclass
class Prompt:
    """Prompt steps (Prompt-DT), batched: rtg (B, P, 1) scaled, obs (B, P, obs_dim) normalised,
    act (B, P, act_dim), timesteps (B, P) long, mask (B, P) bool (False: padding)."""

    rtg: Tensor
    obs: Tensor
    act: Tensor
    timesteps: Tensor
    mask: Tensor

    def to(self, device: torch.device | str) -> "Prompt":
        return Prompt(*(getattr(self, f).to(device) for f in ("rtg", "obs", "act", "timesteps", "mask")))


class DecisionTransformer(nn.Module):
    """DT: a (prompt +) context of up to K steps -> the action at every step's state token."""

    def __init__(self, cfg: DTConfig):
        super().__init__()
        self.cfg = cfg
        self.embed = StepEmbedding(cfg.obs_dim, cfg.act_dim, cfg.max_ep_len, cfg.n_embd)
        self.embed_ln = nn.LayerNorm(cfg.n_embd)
        self.gpt = backbone(cfg.n_layer, cfg.n_head, cfg.n_embd, cfg.dropout, 3 * (cfg.context + cfg.prompt_len))
        self.predict_action = nn.Sequential(nn.Linear(cfg.n_embd, cfg.act_dim), nn.Tanh())

    def prompt_tokens(self, prompt: Prompt | None, batch: int) -> tuple[Tensor | None, Tensor | None]:
        """DT has no prompt (Prompt-DT overrides this)."""
        if prompt is not None:
            raise TenetError("a plain DT takes no prompt")
        return None, None

    def forward(self, rtg: Tensor, obs: Tensor, act: Tensor, timesteps: Tensor, mask: Tensor | None = None,
                prompt: Prompt | None = None) -> Tensor:
        """rtg (B, T, 1), obs (B, T, obs_dim), act (B, T, act_dim), timesteps (B, T), T <= K; mask (B, T)
        bool, False at padded steps (None: no padding) -> actions (B, T, act_dim) in [-1, 1]."""
        batch, steps = obs.shape[:2]
        tokens = self.embed(rtg, obs, act, timesteps)  # (B, 3T, n_embd)
        valid = None if mask is None else mask.repeat_interleave(3, dim=1)  # (B, 3T)
        head, head_valid = self.prompt_tokens(prompt, batch)  # (B, 3P, n_embd), (B, 3P)
        if head is not None:
            tokens = torch.cat([head, tokens], dim=1)
            if valid is not None or not bool(head_valid.all()):
                body = valid if valid is not None else torch.ones(batch, 3 * steps, dtype=torch.bool,
                                                                  device=obs.device)
                valid = torch.cat([head_valid, body], dim=1)
        x = self.embed_ln(tokens)
        out = self.gpt(inputs_embeds=x, attention_mask=None if valid is None else attention_mask(valid))
        hidden = out.last_hidden_state[:, -3 * steps:].reshape(batch, steps, 3, -1)[:, :, 1]  # the s_t tokens
        return self.predict_action(hidden)  # (B, T, act_dim)


def param_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
