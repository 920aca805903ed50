"""The language side of a sentence argument, without torch: its normalised text, the training
description nearest to its embedding, and when that is too far to trust (an extrapolation).

Kept apart from `instantiate` (which needs torch for the hypernetwork) so that `tenet-export`
can check its sentences before it imports anything heavy.
"""

from __future__ import annotations

from tenet.errors import TenetError
from tenet.nearest import Nearest, nearest_training_text

__all__ = ["EXTRAPOLATION_COSINE", "Nearest", "check_distinct", "nearest_training_text", "normalise_sentence"]

# Below this cosine similarity to every training description we call the sentence an
# extrapolation. Measured with all-MiniLM-L6-v2 against the MT50 training (l0) descriptions
# (tests/test_export_cli.py::test_extrapolation_threshold_separates re-checks it on MT10): the
# 1250 held-out phrasings (l0_test, l1, l2) score 0.46-0.99 (5th percentile 0.61) against their
# nearest training description, ten unrelated sentences ("bake a chocolate cake", "what is the
# weather today", ...) 0.13-0.33. 0.4 sits in the gap.
EXTRAPOLATION_COSINE = 0.4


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
