"""No held-out sentence leaks into training (#18 item 4): no training (L0) description is an exact
or near duplicate (all-MiniLM-L6-v2 cosine >= 0.97) of a held-out one (l0_test, l1, l2) of the same
suite.  Templated suites are compared with one goal filled in, the same for both lists."""

from __future__ import annotations

import numpy as np
import pytest

from tenet.suites import get_suite
from tenet.text import load_encoder

NEAR = 0.97
HELD_OUT = ("l0_test", "l1", "l2")
PER_TASK_LISTS = ("mt10", "mt50", "cheetah-dir")
"""suites whose tasks each have their own lists (the others fill one set of templates per goal)"""
KNOWN_NEAR = {"mt50": 82}
"""MT50's descriptions (written before this rule) still hold 82 held-out sentences within 0.97 of a
training one (docs/notes/2026-12-18-descriptions.md): the count may only fall, until it is 0."""


def sentences(suite_name: str) -> tuple[list[str], list[str]]:
    suite = get_suite(suite_name)
    tasks = suite.task_names if suite_name in PER_TASK_LISTS else suite.task_names[:1]
    train = [t for task in tasks for t in suite.descriptions(task, "l0")]
    held = [t for task in tasks for level in HELD_OUT for t in suite.descriptions(task, level)]
    return train, held


@pytest.mark.parametrize("suite_name", ["mt50", "ml1-pick-place", "cheetah-vel", "cheetah-dir", "ant-dir"])
def test_no_held_out_sentence_is_a_training_sentence_or_near_one(suite_name):
    train, held = sentences(suite_name)
    normal = lambda s: " ".join(s.lower().split()).rstrip(".")  # noqa: E731
    exact = sorted({normal(s) for s in train} & {normal(s) for s in held})
    assert not exact, f"held-out sentences also in training: {exact[:5]}"
    encoder = load_encoder("minilm")
    cos = encoder.embed(held) @ encoder.embed(train).T  # unit vectors
    worst = np.argwhere(cos >= NEAR)
    pairs = [(held[i], train[j], round(float(cos[i, j]), 3)) for i, j in worst[:5]]
    near = len(np.unique(worst[:, 0]))
    assert near <= KNOWN_NEAR.get(suite_name, 0), f"{near} near duplicates (cosine >= {NEAR}), e.g. {pairs}"


EVERYDAY_NEAR = {"mt50-everyday-v": 6, "mt50-everyday-blind": 24, "mt50-everyday-blind2": 3, "mt50-everyday-v2": 17}
"""Training (l0) sentences of MT50 within 0.97 of an everyday set's sentence, counted per set when
the set was added: the everyday sets were written blind to the training lists, and common phrasings
("Shut the door.") came out the same.  New training sentences may not add to the count."""


@pytest.mark.parametrize("name", sorted(EVERYDAY_NEAR))
def test_training_sentences_add_no_near_duplicate_of_an_everyday_set(name):
    from tenet.sentence_sets import load_sentence_set

    suite = get_suite("mt50")
    train = [t for task in suite.task_names for t in suite.descriptions(task, "l0")]
    held = [s for texts in load_sentence_set(name, suite).values() for s in texts]
    encoder = load_encoder("minilm")
    cos = encoder.embed(held) @ encoder.embed(train).T
    near = int((cos.max(axis=1) >= NEAR).sum())
    assert near <= EVERYDAY_NEAR[name], f"{near} sentences of {name} have a training sentence within {NEAR}"
