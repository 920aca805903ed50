"""The language side of a sentence argument, without torch: its normalised text, the training
description nearest to its embedding, and when that is too far to trust (an extrapolation).

Kept apart from `instantiate` (which needs torch for the hypernetwork) so that `tenet-export`
can check its sentences before it imports anything heavy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tenet.errors import TenetError

# Below this cosine similarity to every training description we call the sentence an
# extrapolation. Measured with all-MiniLM-L6-v2 against the MT50 training (l0) descriptions
# (tests/test_export_cli.py::test_extrapolation_threshold_separates re-checks it on MT10): the
# 1250 held-out phrasings (l0_test, l1, l2) score 0.46-0.99 (5th percentile 0.61) against their
# nearest training description, ten unrelated sentences ("bake a chocolate cake", "what is the
# weather today", ...) 0.13-0.33. 0.4 sits in the gap.
EXTRAPOLATION_COSINE = 0.4


@dataclass(frozen=True)
class Nearest:
    """The training description closest to the sentence (cosine similarity of unit embeddings)."""

    task: str
    text: str
    cosine: float

def normalise_sentence(words: str | list[str]) -> str:
    """Join positional words with single spaces; an empty sentence is a user error."""
    text = " ".join(words) if isinstance(words, (list, tuple)) else str(words)
    text = " ".join(text.split())
    if not text:
        raise TenetError("the sentence is empty (give the task in words, e.g. \"pick the puck and place it\")")
    return text


def check_distinct(sentences: list[str]) -> None:
    """A bank's sentences must differ by more than spacing or letter case: the text encoder
    (all-MiniLM-L6-v2, uncased) lower-cases its input, so "Open the drawer" and "open the
    drawer" would be one policy twice. TenetError on the first repeat."""
    seen: dict[str, int] = {}
    for k, s in enumerate(sentences):
        key = " ".join(s.split())
        folded = key.casefold()
        if folded in seen:
            other = sentences[seen[folded]]
            if " ".join(other.split()) == key:
                raise TenetError(f'duplicate sentence in the bank: "{key}" (tasks {seen[folded]} and {k}: give '
                                 f'each sentence once)')
            raise TenetError(f'bank sentences "{" ".join(other.split())}" and "{key}" (tasks {seen[folded]} and {k}) '
                             f'differ only in letter case, which the text encoder does not see: both would get '
                             f'the same weights (give each task once)')
        seen[folded] = k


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
