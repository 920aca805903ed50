"""Every build-time path of the float32 dense kernel gives the reference's bits.

runtime_c/tenet_f32.h picks a path by the preprocessor (AVX-512 / AVX / SSE2 vector blocks, the
portable loop); ctest only sees the flags CMake uses. Here runtime_c/tests/test_kernels_f32.c is
built for each path this machine can run, with gcc and clang: each build must pass (0 ULP against
the reference kernel), name the path we asked for, and print the same digest of a full
39-256-128-4 forward pass. Plus the two Python-side contracts the speed work touched: the
emulation's ReLU on NaN, and CPolicy's fast observation path.
"""

from __future__ import annotations

import platform
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen.host import compile_policy, cpu_features
from tenet.codegen.emulate_f32 import exact_f32_act
from tenet.codegen.instantiate import instantiate
from tenet.errors import TenetError
from _helpers import unit

ROOT = Path(__file__).resolve().parents[1]
TEST_C = ROOT / "runtime_c" / "tests" / "test_kernels_f32.c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
X86 = platform.machine() in ("x86_64", "AMD64")


CPU = cpu_features()
# (label, flags, cpu flag needed to run it, expected first line)
PATHS = [
    ("portable -O2", ["-O2", "-DTENET_F32_PORTABLE"], None, "path: portable"),
    ("-O0 is portable", ["-O0"], None, "path: portable"),
    ("sse2", ["-O2", "-march=x86-64"], "sse2", "path: simd, 4 floats per vector, up to 8 vectors"),
    ("avx2", ["-O3", "-march=x86-64-v3"], "avx2", "path: simd, 8 floats per vector, up to 8 vectors"),
    ("avx512", ["-O3", "-march=x86-64-v4"], "avx512f", "path: simd, 16 floats per vector, up to 16 vectors"),
    ("avx512 2-vector blocks", ["-O2", "-march=x86-64-v4", "-DTENET_F32_MAX_NV=2"], "avx512f",
     "path: simd, 16 floats per vector, up to 2 vectors"),
]


def _build_and_run(cc: str, flags: list[str], tmp_path: Path, label: str) -> tuple[str, str]:
    exe = tmp_path / f"k_{cc}_{label.replace(' ', '_')}"
    proc = subprocess.run([cc, *STRICT, *flags, f"-I{ROOT / 'runtime_c'}", str(TEST_C), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, f"{cc} {label}: {proc.stderr[-2000:]}"
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0 and "TENET KERNEL TESTS PASSED" in run.stdout, f"{cc} {label}:\n{run.stdout[-3000:]}"
    digest = subprocess.run([str(exe), "--digest"], capture_output=True, text=True, check=True).stdout.strip()
    return run.stdout.splitlines()[0], digest


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_every_kernel_path_gives_the_same_bits(cc, tmp_path):
    if not shutil.which(cc):
        pytest.skip(f"{cc} is not installed")
    digests = {}
    for label, flags, needs, expected in PATHS:
        if needs is not None and (not X86 or needs not in CPU):
            continue  # this machine cannot run that path
        first, digest = _build_and_run(cc, flags, tmp_path, label)
        assert first.startswith(expected), f"{cc} {label}: built {first!r}, wanted {expected!r}"
        digests[label] = digest
    assert len(digests) >= 2
    assert len(set(digests.values())) == 1, f"{cc}: paths disagree: {digests}"


def test_emulation_relu_turns_nan_into_zero(ckpt):
    """Huge finite observations overflow to +-Inf after normalising, Inf - Inf = NaN inside the
    first layer, and the C ReLU (x > 0 ? x : 0) makes that 0: the emulation must do the same."""
    policy = instantiate(ckpt, "push the puck to the goal", embedding=unit(0))
    cpol = compile_policy(policy)
    rng = np.random.default_rng(5)
    obs = np.where(rng.random((64, policy.spec.obs_dim)) < 0.5, -3e38, 3e38).astype(np.float32)
    obs[:, ::3] = rng.normal(size=obs[:, ::3].shape)  # some ordinary entries too
    with np.errstate(all="ignore"):
        x = (obs - policy.obs_mean.astype(np.float32)) / policy.obs_std.astype(np.float32)
        w0, b0 = (np.asarray(a, np.float32) for a in policy.layers[0])
        h0 = b0 + x @ w0.T  # summation order aside, the same Inf - Inf NaNs appear
    assert np.isnan(h0).any(), "the test needs NaN pre-activations to mean anything"
    c = np.stack([cpol(o) for o in obs])
    e = exact_f32_act(policy, obs)
    assert np.array_equal(c.view(np.uint32), e.view(np.uint32)), np.argwhere(c != e)[:10]


def test_cpolicy_call_accepts_what_it_did(ckpt):
    """The fast path (ndarray of the right shape) and the slow one (lists, other shapes) agree."""
    policy = instantiate(ckpt, "push the puck to the goal", embedding=unit(1))
    cpol = compile_policy(policy)
    obs32 = np.random.default_rng(6).normal(size=(8, policy.spec.obs_dim)).astype(np.float32)
    want = cpol.batch(obs32)
    for k, o in enumerate(obs32):
        for variant in (o, o.astype(np.float64), o.tolist(), np.asfortranarray(obs32)[k], o.astype(np.float64)[None, :][0]):
            assert np.array_equal(cpol(variant), want[k])
        assert np.array_equal(cpol.act_task(0, o.astype(np.float64)), want[k])
    out = cpol(obs32[0])
    out[:] = 7.0  # the caller owns the returned array
    assert np.array_equal(cpol(obs32[0]), want[0])
    for bad in (obs32[0][:-1], obs32[:2], 0.5, [0.0] * 3):
        with pytest.raises(TenetError, match="observation must have shape"):
            cpol(bad)
    with pytest.raises(TenetError, match="observation must have shape"):
        cpol.act_task(0, obs32[:2])
