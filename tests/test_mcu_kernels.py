"""runtime_c's kernel unit tests on the microcontrollers themselves: runtime_c/tests/test_kernels_s8.c
and test_kernels_f32.c (the sources ctest runs on the host) built as firmware images for Cortex-M4F
and Cortex-M33 and run under QEMU. There the int8 kernels take the DSP path on the real
instructions (SXTB16/SMLAD/LDRD/SMMUL/USAT inline assembly, not the host emulation) and the
float32 kernels the FPU-register path (VMLA/VLDM): every check must pass (0 LSB / 0 ULP against
the reference kernels, over shapes with 1-3 leftover outputs, long rows and sums at the int32 bound)
and the digest of the fixed 39-256-128-4 workload must equal the host build's. Skipped (with the
apt-get line) only where the cross toolchain or QEMU is missing; CI installs them."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from tenet.codegen import mcu

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FW = os.path.join(ROOT, "firmware_examples")
RUNTIME = os.path.join(ROOT, "runtime_c")
TARGETS = ["cortex-m4f-an386", "cortex-m33-an505"]  # DSP + single-precision FPU; the M3 has 64 KB of RAM
HOST_FLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, mcu.Build]:
    missing = mcu.missing_requirements(TARGETS)
    if missing:
        pytest.skip(mcu.missing_message(missing))
    gen = str(tmp_path_factory.mktemp("gen"))
    mcu.prepare(FW, None, mcu.default_observations(FW), gen)  # the project also builds the policy images
    root = tmp_path_factory.mktemp("fwk")
    return {t: mcu.build(FW, t, str(root / t), gen, kernel_tests=True) for t in TARGETS}


@pytest.fixture(scope="module")
def host_digests(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """`test_kernels_* --digest` of the portable host build (what ctest compares every path with)."""
    if shutil.which("cc") is None:
        pytest.skip("no host C compiler: install with `apt-get install -y gcc`")
    out = tmp_path_factory.mktemp("host")
    digests = {}
    for kind, defines in (("s8", ["-DTENET_S8_NO_SIMD", "-DTENET_S8_NO_HOST"]), ("f32", ["-DTENET_F32_PORTABLE"])):
        exe = str(out / kind)
        source = os.path.join(RUNTIME, "tests", f"test_kernels_{kind}.c")
        subprocess.run(["cc", *HOST_FLAGS, *defines, f"-I{RUNTIME}", source, "-o", exe], check=True)
        digests[kind] = subprocess.run([exe, "--digest"], capture_output=True, text=True, check=True).stdout.strip()
    return digests


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("kind", ["s8", "f32"])
def test_kernels_pass_on_the_core_with_the_host_digest(builds, host_digests, target: str, kind: str) -> None:
    built = builds[target]
    elf = built.kernel_elfs[kind]
    run = mcu.run_qemu(built.qemu, elf, timeout=60)
    assert run.returncode == 0, run.output[-3000:]
    assert "~~~TENET KERNEL TESTS PASSED~~~" in run.output and "FAIL" not in run.output, run.output[-3000:]
    if kind == "s8":
        assert "(int8, path dsp)" in run.output  # the real instructions, not a fallback
    digest = run.output.strip().splitlines()[-1].strip()
    assert re.fullmatch(r"[0-9a-f]{8}", digest), run.output[-500:]
    assert digest == host_digests[kind], f"{target} {kind}: digest {digest}, host {host_digests[kind]}"
    # the fast paths are really in the image (each a single-instruction asm in the kernels)
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", elf], capture_output=True, text=True, check=True).stdout
    wanted = ("\tsmlad\t", "\tsxtb16\t", "\tldrd\t", "\tsmmul\t", "\tusat\t") if kind == "s8" else \
        ("\tvmla.f32\t", "\tvldmia\t")
    for insn in wanted:
        assert insn in dis, f"{target} {kind}: no {insn.strip()} in the image"
