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


@pytest.fixture(scope="session")
def ckpt(random_ckpt):
    """That checkpoint, loaded (read-only by the tests that share it)."""
    from tenet.codegen.instantiate import load

    return load(random_ckpt)


CPU_LACKS = "this CPU has no "
"""Start of the one skip reason CI accepts (see pytest_runtest_makereport)."""


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI every toolchain and the shipped checkpoint are there: a skip would hide a check.
    The one exception is an instruction set the machine's CPU lacks (.ci/run cannot install one):
    such a test skips with a reason that starts "this CPU has no", and stays a skip."""
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI") == "true" and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        if reason.removeprefix("Skipped: ").startswith(CPU_LACKS):
            return
        report.outcome = "failed"
        report.longrepr = f"skipped under CI, where .ci/run installs everything: {reason}"
