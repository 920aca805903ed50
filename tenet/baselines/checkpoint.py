"""Baseline checkpoints: safetensors tensors + a JSON config in the metadata, like TeNet's own
(tenet/checkpoint.py), under a key of their own, so neither loader mistakes one for the other.

Config ("tenet_baseline" metadata): format, format_version, method (dt | prompt-dt | prompt-dt-hn),
size, model (DTConfig / HNConfig), suite, tasks (the trained tasks; prompts index them),
target_return (per task: the R_0 that DT-family rollouts start from), rtg_scale, prompt_mode,
prompt_count, command, train_args, metrics. Tensors: model.* (the state dict), obs_mean / obs_std,
and for the prompted methods the prompt bank prompt.{rtg, obs, act, timestep, mask, task} (raw
training-seed demonstration steps, data.PromptBank).

Loading never unpickles. Every config field is checked, the model is built on PyTorch's meta device
and every tensor's name, shape and dtype compared with the file's header before a byte of weights
is read or allocated; any problem is one line (TenetError).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file
from torch import nn

from tenet.baselines import METHODS, PROMPT_MODES
from tenet.baselines.data import Normaliser, PromptBank
from tenet.baselines.dt import DTConfig, param_count
from tenet.baselines.models import build, config_class, label
from tenet.baselines.prompt_dt_hn import HNConfig
from tenet.errors import TenetError
from tenet.paths import atomic_output

FORMAT = "tenet-baseline"
FORMAT_VERSION = 1
META_KEY = "tenet_baseline"
TENET_META_KEY = "tenet_config"  # tenet/checkpoint.py's key: a TeNet checkpoint, refused here by name
_PROMPT_TENSORS = {"rtg": "F32", "obs": "F32", "act": "F32", "timestep": "I64", "mask": "BOOL", "task": "I64"}


@dataclass
class Baseline:
    """A loaded baseline: the model (eval mode, no grad) and what its rollouts need."""

    path: Path
    sha256: str
    config: dict
    model: nn.Module
    norm: Normaliser
    prompts: PromptBank | None
    metrics: dict = field(default_factory=dict)

    @property
    def method(self) -> str:
        return self.config["method"]

    @property
    def size(self) -> str:
        return self.config["size"]

    @property
    def label(self) -> str:
        return label(self.method, self.size)

    @property
    def suite(self) -> str:
        return self.config["suite"]

    @property
    def tasks(self) -> list[str]:
        return self.config["tasks"]

    @property
    def cfg(self) -> DTConfig | HNConfig:
        return self.model.cfg

    @property
    def param_count(self) -> int:
        return param_count(self.model)

    @property
    def command(self) -> str:
        return self.config.get("command", "")


def save_baseline(path: str | Path, model: nn.Module, *, method: str, size: str, suite: str, tasks: list[str],
                  norm: Normaliser, target_return: dict[str, float], prompts: PromptBank | None,
                  prompt_mode: str = "last", command: str = "", metrics: dict | None = None,
                  extra: dict | None = None) -> None:
    """Write a baseline checkpoint atomically (temp file + rename)."""
    config = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "method": method, "size": size,
        "model": model.cfg.to_dict(), "suite": suite, "tasks": list(tasks),
        "target_return": {t: float(target_return[t]) for t in tasks}, "rtg_scale": float(norm.rtg_scale),
        "prompt_mode": prompt_mode, "prompt_count": 0 if prompts is None else int(len(prompts.task)),
        "command": command, "metrics": metrics or {}, **(extra or {}),
    }
    tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    tensors["obs_mean"] = torch.as_tensor(np.asarray(norm.obs_mean, dtype=np.float32))
    tensors["obs_std"] = torch.as_tensor(np.asarray(norm.obs_std, dtype=np.float32))
    if prompts is not None:
        for name in _PROMPT_TENSORS:
            value = np.ascontiguousarray(getattr(prompts, name))
            tensors[f"prompt.{name}"] = torch.from_numpy(value.astype(_numpy_dtype(name)))
    with atomic_output(path, "checkpoint") as tmp:
        save_file(tensors, str(tmp), metadata={META_KEY: json.dumps(config, sort_keys=True)})


def _numpy_dtype(name: str):
    return {"F32": np.float32, "I64": np.int64, "BOOL": np.bool_}[_PROMPT_TENSORS[name]]


def load_baseline(path: str | Path) -> Baseline:
    """Load and validate a baseline checkpoint; a TeNet checkpoint, a damaged or foreign file is a
    one-line TenetError."""
    path = Path(path).expanduser()
    if path.is_dir():
        raise TenetError(f"checkpoint '{path}' is a directory, not a checkpoint file")
    if not path.is_file():
        raise TenetError(f"checkpoint '{path}' does not exist")
    try:
        sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            header = {k: (tuple(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()}
            config, cfg = read_config(path, meta)
            check_tensor_header(path, config, cfg, header)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise TenetError(f"checkpoint '{path}' is corrupt or not a safetensors file") from exc
    model = build(config["method"], cfg)
    try:
        model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}, strict=True)
    except RuntimeError as exc:
        raise TenetError(f"checkpoint '{path}' is damaged: its tensors do not match its config") from exc
    if not all(torch.isfinite(p).all() for p in model.parameters()):
        raise TenetError(f"checkpoint '{path}' contains non-finite weights")
    obs_mean, obs_std = tensors["obs_mean"].numpy(), tensors["obs_std"].numpy()
    if not (np.all(np.isfinite(obs_mean)) and np.all(np.isfinite(obs_std)) and np.all(obs_std > 0)):
        raise TenetError(f"checkpoint '{path}' has a bad observation normaliser")
    prompts = None
    if config["prompt_count"]:
        prompts = PromptBank(**{name: tensors[f"prompt.{name}"].numpy() for name in _PROMPT_TENSORS})
        n_tasks = len(config["tasks"])
        if (prompts.task.min() < 0 or prompts.task.max() >= n_tasks or len(np.unique(prompts.task)) != n_tasks
                or not all(np.all(np.isfinite(getattr(prompts, k))) for k in ("rtg", "obs", "act"))
                or not prompts.mask.any(axis=1).all()):
            raise TenetError(f"checkpoint '{path}' is damaged: its prompts do not cover its tasks")
    model.eval().requires_grad_(False)
    norm = Normaliser(obs_mean=obs_mean, obs_std=obs_std, rtg_scale=float(config["rtg_scale"]))
    return Baseline(path=path, sha256=sha256, config=config, model=model, norm=norm, prompts=prompts,
                    metrics=config.get("metrics", {}))


def _size(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 < value < 2**31


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_config(path: Path, meta: dict) -> tuple[dict, DTConfig | HNConfig]:
    """The checkpoint's JSON config, every field checked (one line naming the first bad one)."""
    def bad(what: str) -> TenetError:
        return TenetError(f"'{path}' is not a baseline checkpoint (bad config: {what})")

    if META_KEY not in meta:
        if TENET_META_KEY in meta:
            raise TenetError(f"'{path}' is a TeNet checkpoint, not a baseline: evaluate it with tenet-eval")
        raise bad(f"no '{META_KEY}' metadata")
    try:
        config = json.loads(meta[META_KEY])
    except json.JSONDecodeError:
        raise bad("its JSON does not parse") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise bad("format")
    version = config.get("format_version")
    if not _size(version):
        raise bad(f"format_version {version!r}")
    if version > FORMAT_VERSION:
        raise TenetError(f"checkpoint '{path}' has format version {version}, newer than this TeNet")
    method = config.get("method")
    if method not in METHODS:
        raise bad(f"method {method!r} (this TeNet knows {', '.join(METHODS)})")
    for key in ("size", "suite", "prompt_mode"):
        if not isinstance(config.get(key), str):
            raise bad(f"{key} must be a string")
    tasks = config.get("tasks")
    if not (isinstance(tasks, list) and tasks and all(isinstance(t, str) for t in tasks)
            and len(set(tasks)) == len(tasks)):
        raise bad("tasks must be a non-empty list of distinct task names")
    targets = config.get("target_return")
    if not (isinstance(targets, dict) and set(targets) == set(tasks) and all(_number(v) for v in targets.values())):
        raise bad("target_return must give a finite return for every task")
    if not (_number(config.get("rtg_scale")) and config["rtg_scale"] > 0):
        raise bad("rtg_scale must be a positive number")
    if not isinstance(config.get("metrics", {}), dict):
        raise bad("metrics must be an object")
    try:
        cfg = config_class(method).from_dict(config.get("model"))
    except (TenetError, TypeError) as exc:
        raise bad(f"model: {exc}") from None
    count = config.get("prompt_count")
    if method == "dt":
        if count != 0 or cfg.prompt_len:
            raise bad("a DT has no prompts")
    else:
        if not _size(count) or count > 1_000_000:
            raise bad("prompt_count must be a positive integer")
        if config["prompt_mode"] not in PROMPT_MODES:
            raise bad(f"prompt_mode {config['prompt_mode']!r}")
    return config, cfg


def check_tensor_header(path: Path, config: dict, cfg: DTConfig | HNConfig,
                        header: dict[str, tuple[tuple[int, ...], str]]) -> None:
    """The tensors the config implies (built on the meta device: shapes without memory), by name,
    shape and dtype, against the file's header."""
    with torch.device("meta"):
        expected = {f"model.{k}": (tuple(v.shape), "F32") for k, v in build(config["method"], cfg).state_dict().items()}
    expected["obs_mean"] = expected["obs_std"] = ((cfg.obs_dim,), "F32")
    m, p = config["prompt_count"], cfg.prompt_len
    if m:
        shapes = {"rtg": (m, p), "obs": (m, p, cfg.obs_dim), "act": (m, p, cfg.act_dim), "timestep": (m, p),
                  "mask": (m, p), "task": (m,)}
        expected.update({f"prompt.{k}": (shapes[k], dtype) for k, dtype in _PROMPT_TENSORS.items()})
    missing = sorted(set(expected) - set(header))
    if missing or set(header) - set(expected):
        what = f"lacks {missing[0]}" if missing else f"has an unknown tensor {sorted(set(header) - set(expected))[0]}"
        raise TenetError(f"checkpoint '{path}' is damaged: it {what}")
    for name, (shape, dtype) in expected.items():
        if header[name] != (shape, dtype):
            raise TenetError(f"checkpoint '{path}' is damaged: its tensors do not match its config ({name} is "
                             f"{header[name][1]} {list(header[name][0])}, the config says {dtype} {list(shape)})")


def random_baseline(path: str | Path, method: str = "prompt-dt", suite: str = "mt10", obs_dim: int = 39,
                    act_dim: int = 4, max_ep_len: int = 500, seed: int = 0, tasks: tuple[str, ...] = ("reach-v3",),
                    prompts_per_task: int = 2, **shape) -> Path:
    """A valid, randomly initialised baseline checkpoint for tests and benchmarks (no data needed).
    shape: DTConfig / HNConfig fields (n_layer=1, n_embd=16, ...)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    size = "custom" if shape else ("default" if method == "prompt-dt-hn" else "s")
    if method == "prompt-dt":
        shape = {"prompt_steps": 5, "prompt_episodes": 1, **shape}
    cfg = config_class(method)(obs_dim=obs_dim, act_dim=act_dim, max_ep_len=max_ep_len, **shape)
    model = build(method, cfg)
    prompts = None
    if cfg.prompt_len:
        m, p = prompts_per_task * len(tasks), cfg.prompt_len
        prompts = PromptBank(rtg=rng.uniform(0, 100, (m, p)).astype(np.float32),
                             obs=rng.normal(size=(m, p, obs_dim)).astype(np.float32),
                             act=rng.uniform(-1, 1, (m, p, act_dim)).astype(np.float32),
                             timestep=np.tile(np.arange(p), (m, 1)).astype(np.int64), mask=np.ones((m, p), bool),
                             task=np.repeat(np.arange(len(tasks)), prompts_per_task).astype(np.int64))
    norm = Normaliser(obs_mean=rng.normal(size=obs_dim).astype(np.float32),
                      obs_std=rng.uniform(0.5, 2.0, obs_dim).astype(np.float32), rtg_scale=100.0)
    save_baseline(path, model, method=method, size=size, suite=suite, tasks=list(tasks), norm=norm,
                  target_return={t: 100.0 for t in tasks}, prompts=prompts, command="random_baseline (tests only)")
    return Path(path)
