"""Checkpoint + sentence -> one concrete policy (PolicySpec, float32 layers, normaliser).

This is the only place the exporter touches language (with `sentence`, its torch-free part): after
`instantiate` everything downstream (C header, ONNX, cffi, benchmarks) sees a plain function
obs -> act.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tenet.checkpoint import Checkpoint, load_checkpoint
from tenet.codegen.sentence import EXTRAPOLATION_COSINE, Nearest, nearest_training_text, normalise_sentence
from tenet.errors import TenetError
from tenet.policy import PolicySpec, TorchPolicy, reference_act, unflatten
from tenet.quantities import describe, reading_notes
from tenet.suites import suite_class
from tenet.text import load_encoder

__all__ = ["EXTRAPOLATION_COSINE", "ConcretePolicy", "Nearest", "check_dimensions", "embed_sentence", "from_flat",
           "instantiate", "load", "nearest_training_text", "normalise_sentence"]


@dataclass(frozen=True)
class ConcretePolicy:
    """One instantiated policy: everything a backend needs, float32, plus its provenance."""

    sentence: str
    spec: PolicySpec
    flat: np.ndarray  # (P,) float32, tenet.policy layout: per layer W (out, in) row-major, then b
    obs_mean: np.ndarray  # (obs_dim,) float32
    obs_std: np.ndarray  # (obs_dim,) float32, > 0
    embedding: np.ndarray  # (d,) float32, unit norm
    nearest: Nearest
    suite: str
    encoder: str
    pooling: str
    checkpoint_path: Path
    checkpoint_sha256: str
    quantities: str = ""  # what a checkpoint that reads numbers read from the sentence ("heading 135 deg")
    quantity_notes: tuple[str, ...] = ()  # a number beyond the training range, or one the sentence lacks

    @property
    def layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(W (out, in), b (out,)), ...] float32 views into `flat`."""
        return unflatten(self.spec, self.flat)

    @property
    def param_count(self) -> int:
        return self.spec.param_count

    @property
    def extrapolation(self) -> bool:
        return self.nearest.cosine < EXTRAPOLATION_COSINE

    def torch_policy(self):
        """The same policy as tenet.policy.TorchPolicy (the parity reference)."""
        return TorchPolicy(self.spec, self.flat, self.obs_mean, self.obs_std)

    def reference_act(self, obs: np.ndarray) -> np.ndarray:
        """Float64 numpy reference (tenet.policy.reference_act)."""
        return reference_act(self.spec, self.flat, self.obs_mean, self.obs_std, obs)


def check_dimensions(ckpt) -> None:
    """The checkpoint's policy must fit its suite's observation/action sizes."""
    spec = ckpt.spec
    dims = _suite_dims(ckpt.suite)
    if dims is not None and dims != (spec.obs_dim, spec.act_dim):
        raise TenetError(
            f"checkpoint '{ckpt.path}' has a {spec.obs_dim}-in/{spec.act_dim}-out policy but suite "
            f"{ckpt.suite} has {dims[0]} observations and {dims[1]} actions"
        )


def _suite_dims(suite: str) -> tuple[int, int] | None:
    """(obs_dim, act_dim) of a known suite from its class (no suite or env is built); None for
    a suite this install does not know: nothing to check against."""
    try:
        cls = suite_class(suite)
    except TenetError:
        return None
    return int(cls.obs_dim), int(cls.act_dim)


def load(checkpoint: str | Path):
    """Load a checkpoint (shipped name or path) and check it can be exported."""
    ckpt = load_checkpoint(checkpoint)
    check_dimensions(ckpt)
    return ckpt


def embed_sentence(ckpt, sentence: str, encoder: str | None = None, prog: str = "tenet-export") -> np.ndarray:
    """Embed with the checkpoint's encoder (or a local copy of it at `encoder`)."""
    enc = load_encoder(encoder or ckpt.encoder, pooling=ckpt.pooling)
    z = enc.embed([sentence], prog=prog)
    if z.shape != (1, ckpt.train_embeddings.shape[1]):
        raise TenetError(
            f"encoder '{encoder or ckpt.encoder}' gives {z.shape[1]}-d embeddings but the checkpoint "
            f"was trained with {ckpt.train_embeddings.shape[1]}-d ones"
        )
    return z[0]


def instantiate(ckpt, sentence: str, embedding: np.ndarray | None = None, encoder: str | None = None,
                prog: str = "tenet-export") -> ConcretePolicy:
    """Run the hypernetwork once for `sentence` (or a given embedding) and freeze the result."""
    sentence = normalise_sentence(sentence)
    if embedding is None:
        embedding = embed_sentence(ckpt, sentence, encoder, prog)
    embedding = np.asarray(embedding, dtype=np.float32).reshape(-1)
    flat = np.ascontiguousarray(ckpt.instantiate(embedding[None, :], [sentence])[0], dtype=np.float32)
    return from_flat(ckpt, flat, sentence=sentence, embedding=embedding, encoder=encoder)


def from_flat(ckpt, flat: np.ndarray, *, sentence: str, embedding: np.ndarray,
              encoder: str | None = None) -> ConcretePolicy:
    """Wrap already generated parameters (e.g. from tenet-eval) with the checkpoint's normaliser."""
    spec = ckpt.spec
    flat = np.ascontiguousarray(flat, dtype=np.float32).reshape(-1)
    if flat.shape != (spec.param_count,):
        raise TenetError(f"expected {spec.param_count} policy parameters, got {flat.shape[0]}")
    if not np.all(np.isfinite(flat)):
        raise TenetError("the hypernetwork produced non-finite policy weights for this sentence")
    obs_mean = np.ascontiguousarray(ckpt.obs_mean, dtype=np.float32)
    obs_std = np.ascontiguousarray(ckpt.obs_std, dtype=np.float32)
    if not (np.all(np.isfinite(obs_mean)) and np.all(np.isfinite(obs_std)) and np.all(obs_std > 0)):
        raise TenetError(f"checkpoint '{ckpt.path}' has a non-finite or non-positive normaliser")
    embedding = np.asarray(embedding, dtype=np.float32).reshape(-1)
    return ConcretePolicy(
        sentence=sentence,
        spec=spec,
        flat=flat,
        obs_mean=obs_mean,
        obs_std=obs_std,
        embedding=embedding,
        nearest=nearest_training_text(ckpt, embedding),
        suite=ckpt.suite,
        encoder=encoder or ckpt.encoder,
        pooling=ckpt.pooling,
        checkpoint_path=Path(ckpt.path),
        checkpoint_sha256=ckpt.sha256,
        **quantities_read(ckpt, sentence),
    )


def quantities_read(ckpt: Checkpoint, sentence: str) -> dict:
    """For a checkpoint that reads numbers: what the sentence gives it, and what to warn about."""
    slots = ckpt.quantity_slots
    if not slots:
        return {}
    values = ckpt.quantities(sentence)
    return {"quantities": describe(values, slots), "quantity_notes": tuple(reading_notes(values, slots))}
