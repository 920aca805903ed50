"""Checkpoints: safetensors tensors + a JSON config in the safetensors metadata. Never unpickles.

The exporter rebuilds every shape from the checkpoint alone: PolicySpec, HyperConfig, the
observation normaliser, and the training descriptions with their embeddings (for "nearest
training task" reports) all live inside the one file.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from tenet.errors import TenetError
from tenet.hypernet import HyperConfig, TeNet
from tenet.policy import PolicySpec
from tenet.pretrained import SHIPPED, default_checkpoint_path

FORMAT = "tenet-checkpoint"
FORMAT_VERSION = 1
_META_KEY = "tenet_config"


@dataclass
class Checkpoint:
    """A loaded checkpoint: the hypernetwork plus everything needed to instantiate and deploy."""

    path: Path
    sha256: str
    config: dict
    model: TeNet
    obs_mean: np.ndarray
    obs_std: np.ndarray
    train_embeddings: np.ndarray
    metrics: dict = field(default_factory=dict)

    @property
    def suite(self) -> str:
        return self.config["suite"]

    @property
    def encoder(self) -> str:
        return self.config["encoder"]

    @property
    def pooling(self) -> str:
        return self.config["pooling"]

    @property
    def spec(self) -> PolicySpec:
        return self.model.spec

    @property
    def train_texts(self) -> list[str]:
        return self.config["train_texts"]

    @property
    def train_text_tasks(self) -> list[str]:
        return self.config["train_text_tasks"]

    @property
    def command(self) -> str:
        return self.config.get("command", "")

    def instantiate(self, embeddings: np.ndarray) -> np.ndarray:
        """Text embeddings (k, d) -> flat policy parameters (k, P) float32: one run of g and h."""
        embeddings = np.asarray(embeddings, dtype=np.float32)
        if embeddings.ndim != 2 or embeddings.shape[1] != self.model.cfg.embed_dim:
            raise TenetError(
                f"embedding width {embeddings.shape[-1]} does not match the checkpoint's encoder "
                f"width {self.model.cfg.embed_dim} (encoder {self.encoder})"
            )
        with torch.no_grad():
            theta, _ = self.model(torch.from_numpy(embeddings))
        return theta.numpy().astype(np.float32)


def save_checkpoint(
    path: str | Path,
    model: TeNet,
    *,
    suite: str,
    encoder: str,
    pooling: str,
    obs_mean: np.ndarray,
    obs_std: np.ndarray,
    train_texts: list[str],
    train_text_tasks: list[str],
    train_embeddings: np.ndarray,
    command: str,
    metrics: dict | None = None,
    extra: dict | None = None,
) -> None:
    """Write a checkpoint atomically (temp file + rename)."""

    config = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "suite": suite,
        "encoder": encoder,
        "pooling": pooling,
        "policy_spec": model.spec.to_dict(),
        "hyper_config": model.cfg.to_dict(),
        "train_texts": list(train_texts),
        "train_text_tasks": list(train_text_tasks),
        "command": command,
        "metrics": metrics or {},
        **(extra or {}),
    }
    tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    if model.cfg.head_dtype == "float16":  # the bulk of the file: half the bytes (loads back as float32)
        tensors["model.head.weight"] = tensors["model.head.weight"].to(torch.float16)
    tensors["obs_mean"] = torch.as_tensor(np.asarray(obs_mean, dtype=np.float32))
    tensors["obs_std"] = torch.as_tensor(np.asarray(obs_std, dtype=np.float32))
    tensors["train_embeddings"] = torch.as_tensor(np.asarray(train_embeddings, dtype=np.float32))
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(config, sort_keys=True)})
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load and validate a checkpoint; any problem is a one-line TenetError."""
    path = Path(resolve_checkpoint(str(path)))
    if not path.is_file():
        hint = f" (shipped checkpoints: {', '.join(SHIPPED)})" if os.sep not in str(path) and not path.suffix else ""
        raise TenetError(f"checkpoint '{path}' does not exist{hint}")
    try:
        raw = path.read_bytes()
        sha256 = hashlib.sha256(raw).hexdigest()
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise TenetError(f"checkpoint '{path}' is corrupt or not a safetensors file") from exc
    try:
        config = json.loads(meta[_META_KEY])
        if config.get("format") != FORMAT:
            raise KeyError("format")
        spec = PolicySpec.from_dict(config["policy_spec"])
        hcfg = HyperConfig.from_dict(config["hyper_config"])
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise TenetError(f"'{path}' is not a TeNet checkpoint (missing or bad config)") from exc
    if int(config.get("format_version", 0)) > FORMAT_VERSION:
        raise TenetError(f"checkpoint '{path}' has format version {config['format_version']}, newer than this TeNet")
    model = TeNet(spec, hcfg)
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
        obs_mean = tensors["obs_mean"].numpy()
        obs_std = tensors["obs_std"].numpy()
        train_embeddings = tensors["train_embeddings"].numpy()
    except (KeyError, RuntimeError) as exc:
        raise TenetError(f"checkpoint '{path}' is damaged: its tensors do not match its config") from exc
    if obs_mean.shape != (spec.obs_dim,) or obs_std.shape != (spec.obs_dim,) or not np.all(obs_std > 0):
        raise TenetError(f"checkpoint '{path}' has a bad observation normaliser")
    if not all(torch.isfinite(p).all() for p in model.parameters()):
        raise TenetError(f"checkpoint '{path}' contains non-finite weights")
    if train_embeddings.shape != (len(config["train_texts"]), hcfg.embed_dim):
        raise TenetError(f"checkpoint '{path}' is damaged: training embeddings do not match its texts")
    model.eval().requires_grad_(False)
    return Checkpoint(
        path=path,
        sha256=sha256,
        config=config,
        model=model,
        obs_mean=obs_mean,
        obs_std=obs_std,
        train_embeddings=train_embeddings,
        metrics=config.get("metrics", {}),
    )


def resolve_checkpoint(name_or_path: str) -> Path:
    """A shipped checkpoint's name ("mt50") or a path."""
    if name_or_path in SHIPPED:
        return default_checkpoint_path(name_or_path)
    return Path(name_or_path).expanduser()


def random_checkpoint(path: str | Path, suite: str = "mt10", encoder: str = "minilm", seed: int = 0,
                      obs_dim: int = 39, act_dim: int = 4, embed_dim: int = 384, cond_dim: int = 64,
                      head_dtype: str = "float32") -> Path:
    """A valid, randomly initialised checkpoint for tests (no encoder or data needed)."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    spec = PolicySpec(obs_dim=obs_dim, act_dim=act_dim)
    model = TeNet(spec, HyperConfig(embed_dim=embed_dim, cond_dim=cond_dim, head_dtype=head_dtype))
    model.round_head_to_storage()
    texts = [f"random task {i}" for i in range(4)]
    emb = torch.nn.functional.normalize(torch.randn(len(texts), embed_dim, generator=gen), dim=-1).numpy()
    rng = np.random.default_rng(seed)
    save_checkpoint(
        path, model, suite=suite, encoder=encoder, pooling="mean",
        obs_mean=rng.normal(size=obs_dim).astype(np.float32),
        obs_std=rng.uniform(0.5, 2.0, size=obs_dim).astype(np.float32),
        train_texts=texts, train_text_tasks=[f"task-{i}" for i in range(len(texts))],
        train_embeddings=emb, command="random_checkpoint (tests only)",
    )
    return Path(path)
