"""The training description nearest to a sentence's embedding (numpy only, no torch), so that
`tenet-export` can check a sentence before it imports anything heavy and `tenet-eval` can say,
per sentence, which task's description the policy was generated nearest to."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tenet.errors import TenetError


@dataclass(frozen=True)
class Nearest:
    """The training description closest to the sentence (cosine similarity of unit embeddings)."""

    task: str
    text: str
    cosine: float


def nearest_training_text(ckpt, embedding: np.ndarray) -> Nearest:
    """Training description with the highest cosine similarity (embeddings are unit vectors)."""
    train = np.asarray(ckpt.train_embeddings, dtype=np.float64)
    if train.shape[0] == 0:
        raise TenetError(f"checkpoint '{ckpt.path}' carries no training descriptions")
    z = np.asarray(embedding, dtype=np.float64)
    norms = np.linalg.norm(train, axis=1) * max(np.linalg.norm(z), 1e-12)
    cos = (train @ z) / np.maximum(norms, 1e-12)
    k = int(np.argmax(cos))  # first maximum: deterministic on ties
    return Nearest(task=ckpt.train_text_tasks[k], text=ckpt.train_texts[k], cosine=float(cos[k]))
