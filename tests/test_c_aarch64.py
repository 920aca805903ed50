"""AArch64: the generated float32 and int8 headers cross-compiled with aarch64-linux-gnu-gcc and run
under qemu-aarch64 (user mode) give the very bits of the x86 host build and of the numpy references.

Two targets: -march=armv8-a (int8 on NEON smull/smlal/sadalp; float32 on 4-lane NEON vectors)
and -march=armv8.2-a+dotprod (int8 on sdot). The kernel unit tests (runtime_c/tests) run there
too and must print the digests of the x86 builds. Tolerance 0 ULP / 0 LSB: same operations in
the same order, so any difference is a bug.

Needs Debian's gcc-aarch64-linux-gnu, libc6-dev-arm64-cross and qemu-user (.ci/run installs
them; elsewhere these tests skip, saying so). Binaries are linked -static so qemu needs no
target sysroot.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import emit_c
from tenet.codegen.emulate_f32 import exact_f32_act
from tenet.codegen.instantiate import instantiate
from test_int8 import (INTERNALS_C, STRICT, adversarial_obs, check_all_bits, quantized, recorded_obs,  # noqa: F401
                       run_internals, synthetic_obs, write_header)
from _helpers import unit

ROOT = Path(__file__).resolve().parents[1]
CROSS = "aarch64-linux-gnu-gcc"
QEMU = "qemu-aarch64"
MARCHES = {"armv8-a": "neon", "armv8.2-a+dotprod": "neon-dotprod"}

pytestmark = pytest.mark.skipif(
    not (shutil.which(CROSS) and shutil.which(QEMU)),
    reason="the AArch64 cross toolchain is absent (apt-get install gcc-aarch64-linux-gnu "
           "libc6-dev-arm64-cross qemu-user; CI installs it)")

F32_C = r"""
#include <stdio.h>
#include "{header}"
int main(void)
{{
    float obs[TENET_POLICY_OBS_DIM], act[TENET_POLICY_ACT_DIM];
    while (fread(obs, sizeof obs, 1, stdin) == 1) {{
        tenet_policy_act(obs, act);
        fwrite(act, sizeof act, 1, stdout);
    }}
    return 0;
}}
"""


@pytest.fixture(scope="module")
def policy(ckpt):
    return instantiate(ckpt, "reach the goal", embedding=unit(0))


def cross_build(src: Path, exe: Path, march: str, opt: str = "-O3", *extra: str) -> Path:
    proc = subprocess.run([CROSS, *STRICT, opt, f"-march={march}", "-static", *extra, f"-I{src.parent}",
                           f"-I{ROOT / 'runtime_c'}", str(src), "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, f"{CROSS} -march={march}: {proc.stderr[:3000]}"
    return exe


def qemu(exe: Path, *args: str, stdin: bytes | None = None) -> bytes:
    return subprocess.run([QEMU, str(exe), *args], input=stdin, capture_output=True, check=True,
                          timeout=300).stdout


def test_kernel_unit_tests_and_digests(tmp_path):
    """runtime_c/tests/test_kernels_{s8,f32}.c pass under qemu and print the x86 builds' digests."""
    for kind in ("s8", "f32"):
        src = ROOT / "runtime_c" / "tests" / f"test_kernels_{kind}.c"
        x86 = tmp_path / f"x86_{kind}"
        subprocess.run(["gcc", *STRICT, "-O2", f"-I{ROOT / 'runtime_c'}", str(src), "-o", str(x86)], check=True)
        want = subprocess.run([str(x86), "--digest"], capture_output=True, text=True, check=True).stdout
        for march, path in MARCHES.items():
            for opt in ("-O2", "-O3"):
                exe = cross_build(src, tmp_path / f"a64_{kind}_{march}{opt}", march, opt)
                out = qemu(exe).decode()
                assert "TENET KERNEL TESTS PASSED" in out, out[-3000:]
                if kind == "s8":
                    assert f"path {path})" in out, out.splitlines()[-1]  # the NEON path, not a fallback
                assert qemu(exe, "--digest").decode() == want, f"{kind} {march} {opt}"


def test_int8_header_bit_identical_to_x86_and_numpy(tmp_path, quantized, policy):
    """Every integer of every layer and the action bits: qemu-aarch64 == x86 host build == numpy."""
    header = write_header(tmp_path, quantized)
    obs = np.concatenate([synthetic_obs(policy, 600, 31), adversarial_obs(policy, 300), recorded_obs()])
    x86 = run_internals(tmp_path, header, obs, ("-march=native",), opt="-O3")
    src = tmp_path / "internals_a64.c"
    src.write_text(INTERNALS_C.format(header=header.name, P="TENET_POLICY", p="tenet_policy"))
    rec = np.dtype([("x", "i1", 39), ("h0", "i1", 256), ("h1", "i1", 128), ("act", "<f4", 4), ("pub", "<f4", 4)])
    for march in MARCHES:
        exe = cross_build(src, tmp_path / f"int8_{march}", march)
        dis = subprocess.run(["aarch64-linux-gnu-objdump", "-d", str(exe)], capture_output=True, text=True).stdout
        if "dotprod" in march:
            assert "\tsdot\t" in dis, march
        else:
            assert "\tsmlal" in dis and "\tsdot\t" not in dis, march
        raw = np.frombuffer(qemu(exe, stdin=np.ascontiguousarray(obs, np.float32).tobytes()), dtype=rec)
        got = {k: raw[k] for k in rec.names}
        check_all_bits(got, quantized, obs, f"aarch64 {march}")
        for k in rec.names:
            assert np.array_equal(got[k].view(np.uint8), x86[k].view(np.uint8)), f"{march} {k} differs from x86"


def test_f32_header_bit_identical_to_x86_and_emulation(tmp_path, policy):
    """The float32 header: qemu-aarch64 actions == x86 -O3 -march=native actions == exact_f32_act."""
    header = tmp_path / "tenet_policy.h"
    header.write_text(emit_c.render_header(policy, filename=header.name, command="pytest"))
    src = tmp_path / "f32.c"
    src.write_text(F32_C.format(header=header.name))
    obs = np.concatenate([synthetic_obs(policy, 600, 32), adversarial_obs(policy, 300), recorded_obs()])
    stdin = np.ascontiguousarray(obs, np.float32).tobytes()
    x86_exe = tmp_path / "f32_x86"
    subprocess.run(["gcc", *STRICT, "-O3", "-march=native", f"-I{tmp_path}", str(src), "-o", str(x86_exe)], check=True)
    x86 = np.frombuffer(subprocess.run([str(x86_exe)], input=stdin, capture_output=True, check=True).stdout, "<u4")
    want = exact_f32_act(policy, obs).view(np.uint32).reshape(-1)
    assert np.array_equal(x86, want), np.argwhere(x86 != want)[:10]
    for march in MARCHES:
        got = np.frombuffer(qemu(cross_build(src, tmp_path / f"f32_{march}", march), stdin=stdin), "<u4")
        bad = np.argwhere(got != x86)
        assert not len(bad), f"{march}: {len(bad)} action bits differ from x86, first at {bad[:10].ravel()}"


def test_int8_header_calls_no_function(tmp_path, quantized):
    """The NEON paths compile to code that calls nothing (no memcpy/memset a no-libc image lacks),
    with gcc and, where it can target AArch64, clang, at every optimisation level."""
    header = write_header(tmp_path, quantized)
    (tmp_path / "ctl.c").write_text(f'#include "{header.name}"\nvoid ctl(const float *o, float *a);\n'
                                    "void ctl(const float *o, float *a) { tenet_policy_act(o, a); }\n")
    compilers = [[CROSS]]
    if shutil.which("clang"):
        compilers.append(["clang", "--target=aarch64-linux-gnu"])
    for cc in compilers:
        for march in MARCHES:
            for opt in ("-O1", "-O2", "-O3", "-Os"):
                proc = subprocess.run([*cc, *STRICT, opt, f"-march={march}", "-c", "ctl.c", "-o", "ctl.o"], cwd=tmp_path,
                                      capture_output=True, text=True)
                assert proc.returncode == 0, f"{cc[0]} {march} {opt}: {proc.stderr[:2000]}"
                nm = subprocess.run(["aarch64-linux-gnu-nm", "-u", "ctl.o"], cwd=tmp_path, capture_output=True,
                                    text=True, check=True).stdout
                assert not nm.split(), f"{cc[0]} -march={march} {opt}: calls {nm.split()}"
