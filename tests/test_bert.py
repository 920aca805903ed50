"""Our plain-torch BERT path computes the same sentence embeddings as transformers."""

from __future__ import annotations

import numpy as np

from tenet.text import TextEncoder

SENTENCES = [
    "Pick up the puck and place it at the goal.",
    "open the drawer",
    "What I need is for the robot to press the button on top of the box from above, please.",
]


def test_bert_backend_matches_transformers():
    ours = TextEncoder("minilm", backend="bert")
    ref = TextEncoder("minilm", backend="transformers")
    a, b = ours._encode(SENTENCES, "t"), ref._encode(SENTENCES, "t")
    assert np.max(np.abs(a - b)) < 1e-5
    assert ours.count_tokens(SENTENCES[2]) == ref.count_tokens(SENTENCES[2])


def test_bert_backend_truncates_like_transformers():
    long = "reach the goal position " * 200
    ours = TextEncoder("minilm", backend="bert")
    ref = TextEncoder("minilm", backend="transformers")
    assert np.max(np.abs(ours._encode([long], "t") - ref._encode([long], "t"))) < 1e-5


def test_default_encoder_uses_the_fast_path():
    assert TextEncoder("minilm").backend == "bert"
