"""The C side through its own build: cmake configure + build + ctest, with and without a header."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def cmake_ctest(build: Path, *defs: str) -> str:
    subprocess.run(["cmake", "-S", str(ROOT), "-B", str(build), *defs], check=True, capture_output=True, text=True)
    b = subprocess.run(["cmake", "--build", str(build), "-j1"], capture_output=True, text=True)
    assert b.returncode == 0, b.stdout[-3000:] + b.stderr[-3000:]
    t = subprocess.run(["ctest", "--test-dir", str(build), "--output-on-failure"], capture_output=True, text=True)
    assert t.returncode == 0, t.stdout[-4000:]
    return t.stdout


@pytest.mark.skipif(not shutil.which("cmake") or not shutil.which("ctest"), reason="cmake is not installed")
def test_kernel_tests_only(tmp_path):
    out = cmake_ctest(tmp_path / "build")
    assert "kernels_f32_O2_O3_bit_identical" in out and "100% tests passed" in out
    assert "policy_" not in out  # no header given: no harness targets


@pytest.mark.skipif(not shutil.which("cmake") or not shutil.which("ctest"), reason="cmake is not installed")
def test_harness_for_a_header(tmp_path):
    from tenet.checkpoint import random_checkpoint
    from tenet.codegen.host import CPolicy
    from tenet.codegen.emit_c import render_header
    from tenet.codegen.instantiate import instantiate, load

    ck = load(random_checkpoint(tmp_path / "r.safetensors", suite="mt10"))
    z = np.random.default_rng(0).normal(size=384).astype(np.float32)
    policy = instantiate(ck, "close the window", embedding=z / np.linalg.norm(z))
    header = tmp_path / "window.h"
    header.write_text(render_header(policy, name="window", filename="window.h", command="pytest"))
    build = tmp_path / "build"
    out = cmake_ctest(build, f"-DTENET_POLICY_HEADER={header}")
    for name in ("policy_finite_clipped_actions", "policy_O2_O3_bit_identical", "policy_bench_smoke",
                 "policy_float_contract_without_the_flag"):
        assert name in out
    # the CMake-built shared library is the same C ABI that cffi loads
    lib = CPolicy(build / "libtenet_policy.so")
    obs = np.random.default_rng(1).normal(size=(50, 39)).astype(np.float32)
    got = np.stack([lib(o) for o in obs])
    assert np.abs(got - policy.reference_act(obs)).max() <= 1e-6
