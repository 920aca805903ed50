"""Checkpoints round-trip, and anything damaged or foreign is refused with a TenetError."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from tenet.checkpoint import load_checkpoint
from tenet.errors import TenetError


def test_round_trip_instantiates_the_same_policy(random_ckpt):
    a, b = load_checkpoint(random_ckpt), load_checkpoint(random_ckpt)
    assert a.sha256 == b.sha256 and len(a.sha256) == 64
    theta = a.instantiate(a.train_embeddings)
    assert theta.shape == (len(a.train_texts), a.spec.param_count)
    assert np.array_equal(theta, b.instantiate(b.train_embeddings))
    assert a.suite == "mt10" and a.encoder == "minilm" and a.obs_mean.shape == (39,)


def test_wrong_embedding_width_is_refused(random_ckpt):
    with pytest.raises(TenetError, match="embedding width"):
        load_checkpoint(random_ckpt).instantiate(np.zeros((1, 7), np.float32))


def test_missing_checkpoint(tmp_path):
    with pytest.raises(TenetError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.safetensors")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip-header"])
def test_corrupt_checkpoint_is_refused(random_ckpt, tmp_path, damage):
    raw = bytearray(random_ckpt.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "garbage":
        raw = bytearray(b"not a checkpoint at all")
    else:
        raw[8:40] = b"{" * 32
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(bytes(raw))
    with pytest.raises(TenetError):
        load_checkpoint(bad)


def test_foreign_safetensors_is_not_a_tenet_checkpoint(tmp_path):
    path = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(3)}, str(path))
    with pytest.raises(TenetError, match="not a TeNet checkpoint"):
        load_checkpoint(path)


def test_tensor_that_disagrees_with_config_is_refused(random_ckpt, tmp_path):
    from safetensors import safe_open

    with safe_open(str(random_ckpt), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    tensors["model.head.weight"] = tensors["model.head.weight"][:, :3].contiguous()
    path = tmp_path / "mismatch.safetensors"
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(TenetError, match="damaged"):
        load_checkpoint(path)


def test_checkpoint_file_is_safetensors_not_pickle(random_ckpt):
    head = random_ckpt.read_bytes()[:16]
    assert not head.startswith(b"\x80")  # pickle protocol marker
    n = int.from_bytes(head[:8], "little")
    assert 0 < n < 10_000_000 and head[8:9] == b"{"


def test_float16_head_halves_the_file_and_loads_what_was_saved(tmp_path):
    from safetensors import safe_open

    from tenet.checkpoint import random_checkpoint

    f32 = random_checkpoint(tmp_path / "f32.safetensors", cond_dim=32)
    f16 = random_checkpoint(tmp_path / "f16.safetensors", cond_dim=32, head_dtype="float16")
    assert f16.stat().st_size < 0.6 * f32.stat().st_size
    with safe_open(str(f16), framework="pt") as f:
        assert f.get_tensor("model.head.weight").dtype == torch.float16
    a, b = load_checkpoint(f32), load_checkpoint(f16)
    assert b.model.cfg.head_dtype == "float16" and b.model.head.weight.dtype == torch.float32
    # same seed: the float16 file holds exactly the float32 head rounded to float16
    assert torch.equal(b.model.head.weight, a.model.head.weight.half().float())
    ta, tb = a.instantiate(a.train_embeddings), b.instantiate(b.train_embeddings)
    assert 0 < np.abs(ta - tb).max() < 1e-3


def test_unknown_head_dtype_is_refused(tmp_path):
    from tenet.checkpoint import random_checkpoint

    with pytest.raises(TenetError, match="head dtype"):
        random_checkpoint(tmp_path / "x.safetensors", head_dtype="int4")
