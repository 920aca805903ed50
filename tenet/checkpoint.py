"""Checkpoints: safetensors tensors + a JSON config in the safetensors metadata. Never unpickles.

The exporter rebuilds every shape from the checkpoint alone: PolicySpec, HyperConfig, the
observation normaliser, and the training descriptions with their embeddings (for "nearest
training task" reports) all live inside the one file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from tenet.errors import TenetError
from tenet.paths import atomic_output
from tenet.hypernet import HEAD_DTYPES, HEAD_FORMS, HyperConfig, TeNet
from tenet.policy import PolicySpec
from tenet.pretrained import SHIPPED, default_checkpoint_path
from tenet.quantities import QuantitySlot, feature_dim, read_slots, sentence_features, spec_from_dict

FORMAT = "tenet-checkpoint"
FORMAT_VERSION = 3  # the newest this TeNet reads and the one it writes: 2 added the non-dense head forms, 3
# stores the training embeddings in float16 (they only rank sentences by cosine); an older TeNet refuses
# a newer file as "newer" rather than "damaged"
EMBEDDINGS_F16_SINCE = 3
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

    @property
    def quantity_slots(self) -> tuple[QuantitySlot, ...]:
        """The numbers this checkpoint reads from a sentence beside its embedding (empty: none)."""
        return spec_from_dict(self.config["quantities"]) if "quantities" in self.config else ()

    def quantities(self, sentence: str) -> np.ndarray:
        """The slot values a sentence gives this checkpoint (NaN where it names none)."""
        return read_slots(sentence, self.quantity_slots)

    def instantiate(self, embeddings: np.ndarray, sentences: list[str] | None = None) -> np.ndarray:
        """Text embeddings (k, d) -> flat policy parameters (k, P) float32: one run of g and h.
        A checkpoint that reads quantities needs the k sentences too."""
        embeddings = np.asarray(embeddings, dtype=np.float32)
        if embeddings.ndim != 2 or embeddings.shape[1] != self.model.cfg.embed_dim:
            raise TenetError(
                f"embedding width {embeddings.shape[-1]} does not match the checkpoint's encoder "
                f"width {self.model.cfg.embed_dim} (encoder {self.encoder})"
            )
        q = None
        if self.model.cfg.quantity_dim:
            if sentences is None or len(sentences) != len(embeddings):
                raise TenetError("this checkpoint reads the numbers of each sentence: give the sentences too")
            q = torch.from_numpy(sentence_features(list(sentences), self.quantity_slots))
        with torch.no_grad():
            theta, _ = self.model(torch.from_numpy(embeddings), q)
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
        for name in _head_tensors(tensors):
            tensors[name] = tensors[name].to(torch.float16)
    tensors["obs_mean"] = torch.as_tensor(np.asarray(obs_mean, dtype=np.float32))
    tensors["obs_std"] = torch.as_tensor(np.asarray(obs_std, dtype=np.float32))
    tensors["train_embeddings"] = torch.as_tensor(np.asarray(train_embeddings, dtype=np.float16))
    with atomic_output(path, "checkpoint") as tmp:
        save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(config, sort_keys=True)})


_WRITTEN_KEYS = ("format", "format_version", "suite", "encoder", "pooling", "policy_spec", "hyper_config",
                 "train_texts", "train_text_tasks", "command", "metrics")


def resave_checkpoint(ckpt: Checkpoint, path: str | Path) -> None:
    """Write a loaded checkpoint again in this TeNet's format: the same weights, normaliser, texts,
    command, metrics and recorded settings (train_args, quantities, grounding, ...)."""
    save_checkpoint(path, ckpt.model, suite=ckpt.suite, encoder=ckpt.encoder, pooling=ckpt.pooling,
                    obs_mean=ckpt.obs_mean, obs_std=ckpt.obs_std, train_texts=ckpt.train_texts,
                    train_text_tasks=ckpt.train_text_tasks, train_embeddings=ckpt.train_embeddings,
                    command=ckpt.config["command"], metrics=ckpt.metrics,
                    extra={k: v for k, v in ckpt.config.items() if k not in _WRITTEN_KEYS})


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load and validate a checkpoint; any problem is a one-line TenetError.

    The config is checked field by field and against the tensor shapes in the file's header
    before anything is allocated: a small file cannot make us build a large model."""
    path = Path(resolve_checkpoint(str(path)))
    if path.is_dir():
        raise TenetError(f"checkpoint '{path}' is a directory, not a checkpoint file")
    if not path.is_file():
        hint = f" (shipped checkpoints: {', '.join(SHIPPED)})" if os.sep not in str(path) and not path.suffix else ""
        raise TenetError(f"checkpoint '{path}' does not exist{hint}")
    try:
        raw = path.read_bytes()
        sha256 = hashlib.sha256(raw).hexdigest()
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            header = {k: (tuple(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()}
            config, spec, hcfg = read_config(path, meta)
            check_tensor_header(path, config, spec, hcfg, header)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise TenetError(f"checkpoint '{path}' is corrupt or not a safetensors file") from exc
    model = TeNet(spec, hcfg)
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
        obs_mean = tensors["obs_mean"].numpy()
        obs_std = tensors["obs_std"].numpy()
        train_embeddings = tensors["train_embeddings"].float().numpy()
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


def _size(value: object) -> bool:
    """A positive integer size (JSON int, not bool or float) below 2**31."""
    return isinstance(value, int) and not isinstance(value, bool) and 0 < value < 2**31


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_config(path: Path, meta: dict) -> tuple[dict, PolicySpec, HyperConfig]:
    """The checkpoint's JSON config, every field checked (one line naming the first bad one)."""
    def bad(what: str) -> TenetError:
        return TenetError(f"'{path}' is not a TeNet checkpoint (bad config: {what})")

    if _META_KEY not in meta:
        raise bad(f"no '{_META_KEY}' metadata")
    try:
        config = json.loads(meta[_META_KEY])
    except json.JSONDecodeError:
        raise bad("its JSON does not parse") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise bad("format")
    version = config.get("format_version")
    if not _size(version):
        raise bad(f"format_version {version!r}")
    if version > FORMAT_VERSION:
        raise TenetError(f"checkpoint '{path}' has format version {version}, newer than this TeNet")
    for key in ("suite", "encoder", "pooling"):
        if not isinstance(config.get(key), str):
            raise bad(f"{key} must be a string")
    texts, tasks = config.get("train_texts"), config.get("train_text_tasks")
    if not (isinstance(texts, list) and texts and all(isinstance(s, str) for s in texts)):
        raise bad("train_texts must be a non-empty list of strings")
    if not (isinstance(tasks, list) and len(tasks) == len(texts) and all(isinstance(s, str) for s in tasks)):
        raise bad("train_text_tasks must name one task per training text")
    if not isinstance(config.get("metrics", {}), dict):
        raise bad("metrics must be an object")
    ps, hc = config.get("policy_spec"), config.get("hyper_config")
    if not isinstance(ps, dict) or not _size(ps.get("obs_dim")) or not _size(ps.get("act_dim")):
        raise bad("policy_spec obs_dim / act_dim must be positive integers")
    hidden = ps.get("hidden")
    if not (isinstance(hidden, list) and hidden and all(_size(h) for h in hidden)):
        raise bad("policy_spec hidden must be a list of positive integers")
    if not isinstance(ps.get("activation", "relu"), str):
        raise bad("policy_spec activation must be a string")
    if not isinstance(hc, dict) or not all(_size(hc.get(k)) for k in ("embed_dim", "cond_dim", "proj_hidden")):
        raise bad("hyper_config embed_dim / cond_dim / proj_hidden must be positive integers")
    if not all(_number(hc.get(k)) for k in ("offset_scale", "log_std_min", "log_std_max")):
        raise bad("hyper_config offset_scale / log_std_min / log_std_max must be finite numbers")
    if hc.get("head_dtype", "float32") not in HEAD_DTYPES:
        raise bad(f"hyper_config head_dtype {hc.get('head_dtype')!r}")
    head = hc.get("head", "dense")  # checkpoints before head forms: dense
    if head not in HEAD_FORMS:
        raise bad(f"hyper_config head {head!r} (this TeNet knows {', '.join(HEAD_FORMS)})")
    if head != "dense" and version < 2:
        raise bad(f"a {head} head in a format_version {version} file")
    for key in ("head_rank", "head_chunk", "chunk_embed_dim", "head_hidden"):
        if key in hc and not _size(hc[key]):
            raise bad(f"hyper_config {key} must be a positive integer")
    quantity_dim = hc.get("quantity_dim", 0)
    if not (_size(quantity_dim) or quantity_dim == 0):
        raise bad("hyper_config quantity_dim must be a non-negative integer")
    if quantity_dim or "quantities" in config:
        if not isinstance(config.get("quantities"), dict):
            raise bad("quantity_dim without a quantities spec")
        slots = spec_from_dict(config["quantities"])  # a newer spec: one line, "upgrade TeNet"
        if feature_dim(slots) != quantity_dim:
            raise bad(f"its quantities give {feature_dim(slots)} features, hyper_config says {quantity_dim}")
    return config, PolicySpec.from_dict(ps), HyperConfig.from_dict(hc)


def check_tensor_header(path: Path, config: dict, spec: PolicySpec, hcfg: HyperConfig,
                        header: dict[str, tuple[tuple[int, ...], str]]) -> None:
    """The tensors the config implies, by name, shape and dtype, against the file's header (built on
    PyTorch's meta device: shapes without memory). Every head form's tensors (dense weight, low-rank
    factors, chunk embeddings and generator) are named and sized by the config alone."""
    with torch.device("meta"):
        expected = {f"model.{k}": (tuple(v.shape), "F32") for k, v in TeNet(spec, hcfg).state_dict().items()}
    if hcfg.head_dtype == "float16":
        for name in _head_tensors(expected):
            expected[name] = (expected[name][0], "F16")
    expected["obs_mean"] = expected["obs_std"] = ((spec.obs_dim,), "F32")
    f16 = config["format_version"] >= EMBEDDINGS_F16_SINCE
    expected["train_embeddings"] = ((len(config["train_texts"]), hcfg.embed_dim), "F16" if f16 else "F32")
    missing = sorted(set(expected) - set(header))
    if missing or set(header) - set(expected):
        what = f"lacks {missing[0]}" if missing else f"has an unknown tensor {sorted(set(header) - set(expected))[0]}"
        raise TenetError(f"checkpoint '{path}' is damaged: it {what}")
    for name, (shape, dtype) in expected.items():
        if header[name] != (shape, dtype):
            raise TenetError(f"checkpoint '{path}' is damaged: its tensors do not match its config ({name} is "
                             f"{header[name][1]} {list(header[name][0])}, the config says {dtype} {list(shape)})")


def _head_tensors(names) -> list[str]:
    """The head's tensor names (stored in the head dtype), whatever its form."""
    return [k for k in names if k.startswith("model.head.")]


def resolve_checkpoint(name_or_path: str) -> Path:
    """A shipped checkpoint's name ("mt50") or a path."""
    if name_or_path in SHIPPED:
        return default_checkpoint_path(name_or_path)
    return Path(name_or_path).expanduser()


def random_checkpoint(path: str | Path, suite: str = "mt10", encoder: str = "minilm", seed: int = 0,
                      obs_dim: int = 39, act_dim: int = 4, embed_dim: int = 384, cond_dim: int = 64,
                      head_dtype: str = "float32", **head_form) -> Path:
    """A valid, randomly initialised checkpoint for tests (no encoder or data needed). head_form: the
    HyperConfig head fields (head="lowrank", head_rank=8, ...)."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    spec = PolicySpec(obs_dim=obs_dim, act_dim=act_dim)
    model = TeNet(spec, HyperConfig(embed_dim=embed_dim, cond_dim=cond_dim, head_dtype=head_dtype, **head_form))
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
