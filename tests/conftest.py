"""Shared fixtures: every test gets its own cache directory, so nothing leaks between runs."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path_factory.getbasetemp() / "tenet-cache"))


@pytest.fixture(scope="session")
def random_ckpt(tmp_path_factory):
    """A valid, randomly initialised MT10-shaped checkpoint."""
    from tenet.checkpoint import random_checkpoint

    return random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.safetensors")
