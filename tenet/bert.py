"""A small BERT encoder in plain torch, loaded straight from a model directory's safetensors.

Why: importing transformers costs ~3 s here, more than the rest of `tenet-export` together. For
BERT-family encoders (all-MiniLM-L6-v2 is one) this module computes the same last hidden states
(checked against transformers in tests/test_bert.py) with only `tokenizers` and torch.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch
from safetensors.torch import load_file
from tokenizers import Tokenizer
from torch import Tensor


def supports(model_dir: Path) -> bool:
    """True for a BERT model directory this module can run (absolute positions, GELU, safetensors)."""
    try:
        cfg = json.loads((model_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (
        cfg.get("model_type") == "bert"
        and cfg.get("hidden_act", "gelu") == "gelu"
        and cfg.get("position_embedding_type", "absolute") == "absolute"
        and (model_dir / "model.safetensors").is_file()
        and (model_dir / "tokenizer.json").is_file()
    )


class BertEncoder:
    """Tokenise and run a BERT encoder; returns last hidden states and the attention mask."""

    def __init__(self, model_dir: Path):
        cfg = json.loads((model_dir / "config.json").read_text())
        self.hidden = int(cfg["hidden_size"])
        self.heads = int(cfg["num_attention_heads"])
        self.layers = int(cfg["num_hidden_layers"])
        self.eps = float(cfg.get("layer_norm_eps", 1e-12))
        self.max_tokens = int(cfg.get("max_position_embeddings", 512))
        tok_cfg_path = model_dir / "tokenizer_config.json"
        if tok_cfg_path.is_file():
            limit = json.loads(tok_cfg_path.read_text()).get("model_max_length")
            if isinstance(limit, int) and 0 < limit < self.max_tokens:
                self.max_tokens = limit
        self.tokenizer = Tokenizer.from_file(str(model_dir / "tokenizer.json"))
        self.tokenizer.no_truncation()
        self.tokenizer.no_padding()
        self._weights_path = model_dir / "model.safetensors"
        self._w: dict[str, Tensor] | None = None

    @property
    def w(self) -> dict[str, Tensor]:
        """Weights, read on first use: an export whose embedding is cached never loads them."""
        if self._w is None:
            raw = load_file(str(self._weights_path))
            prefix = "bert." if any(k.startswith("bert.") for k in raw) else ""
            self._w = {k[len(prefix) :]: v.float() for k, v in raw.items() if k.startswith(prefix)}
        return self._w

    def count_tokens(self, text: str) -> int:
        return len(self.tokenizer.encode(text).ids)

    def __call__(self, texts: list[str]) -> tuple[Tensor, Tensor]:
        """texts -> (hidden (B, L, H), mask (B, L)); truncation at max_tokens keeps [SEP] last."""
        encs = [self.tokenizer.encode(t) for t in texts]
        ids = [e.ids if len(e.ids) <= self.max_tokens else e.ids[: self.max_tokens - 1] + e.ids[-1:] for e in encs]
        length = max(len(i) for i in ids)
        input_ids = torch.zeros(len(ids), length, dtype=torch.long)
        mask = torch.zeros(len(ids), length, dtype=torch.long)
        for row, seq in enumerate(ids):
            input_ids[row, : len(seq)] = torch.tensor(seq)
            mask[row, : len(seq)] = 1
        with torch.no_grad():
            return self._forward(input_ids, mask), mask

    def _ln(self, x: Tensor, name: str) -> Tensor:
        return torch.nn.functional.layer_norm(x, (self.hidden,), self.w[f"{name}.weight"], self.w[f"{name}.bias"], self.eps)

    def _dense(self, x: Tensor, name: str) -> Tensor:
        return torch.nn.functional.linear(x, self.w[f"{name}.weight"], self.w[f"{name}.bias"])

    def _forward(self, input_ids: Tensor, mask: Tensor) -> Tensor:
        b, length = input_ids.shape
        w = self.w
        x = (
            w["embeddings.word_embeddings.weight"][input_ids]
            + w["embeddings.position_embeddings.weight"][:length].unsqueeze(0)
            + w["embeddings.token_type_embeddings.weight"][0]
        )
        x = self._ln(x, "embeddings.LayerNorm")  # (B, L, H)
        head_dim = self.hidden // self.heads
        bias = (1.0 - mask[:, None, None, :].float()) * torch.finfo(torch.float32).min  # (B, 1, 1, L)
        for i in range(self.layers):
            p = f"encoder.layer.{i}"

            def split(t: Tensor) -> Tensor:
                return t.view(b, length, self.heads, head_dim).transpose(1, 2)  # (B, heads, L, d)

            q = split(self._dense(x, f"{p}.attention.self.query"))
            k = split(self._dense(x, f"{p}.attention.self.key"))
            v = split(self._dense(x, f"{p}.attention.self.value"))
            scores = q @ k.transpose(-1, -2) / math.sqrt(head_dim) + bias  # (B, heads, L, L)
            ctx = (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, length, self.hidden)
            x = self._ln(x + self._dense(ctx, f"{p}.attention.output.dense"), f"{p}.attention.output.LayerNorm")
            ff = torch.nn.functional.gelu(self._dense(x, f"{p}.intermediate.dense"))
            x = self._ln(x + self._dense(ff, f"{p}.output.dense"), f"{p}.output.LayerNorm")
        return x
