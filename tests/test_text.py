"""The default encoder loads offline and embeds; bad encoder paths are clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tenet.errors import TenetError
from tenet.text import check_instruction, load_encoder


def test_default_encoder_embeds_offline_unit_vectors():
    enc = load_encoder("minilm")
    v = enc.embed(["open the drawer", "pull the drawer open", "press the red button"])
    assert v.shape == (3, 384) and v.dtype == np.float32
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    assert v[0] @ v[1] > v[0] @ v[2]  # a paraphrase is nearer than another task


def test_embedding_cache_returns_identical_vectors():
    enc = load_encoder("minilm")
    first = enc.embed(["close the window"])
    assert np.array_equal(first, enc.embed(["close the window"]))


def test_over_long_instruction_is_truncated_with_a_warning(capfd):
    enc = load_encoder("minilm")
    v = enc.embed(["reach the goal " * 400], prog="tenet-test")
    assert v.shape == (1, 384)
    assert "truncated to the encoder limit of 512" in capfd.readouterr().err


def test_missing_encoder_directory(tmp_path):
    with pytest.raises(TenetError, match="does not exist"):
        load_encoder(str(tmp_path / "nowhere"))


def test_directory_that_is_not_a_model(tmp_path):
    with pytest.raises(TenetError, match="not a Hugging Face model directory"):
        load_encoder(str(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "resnet"}))
    with pytest.raises(TenetError):
        load_encoder(str(tmp_path))


def test_empty_instruction_is_refused():
    with pytest.raises(TenetError, match="empty"):
        check_instruction("   \n ")
    assert check_instruction("  open   the drawer ") == "open the drawer"
