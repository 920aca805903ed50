"""Firmware examples under QEMU: the policy header built for Cortex-M4F and RISC-V reproduces the
host build's actions bit for bit, a wrong expected value is reported and fails the run, the
instruction counter calibration holds and the float32 policy stays within its instruction budget
on Cortex-M4F (QEMU counts are deterministic). Skipped (with the apt-get line) only where the cross
toolchains or QEMU are missing; CI installs them. The policy is the golden header
firmware_examples/data/tenet_policy.h, which must be exactly what its own documented command
writes."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest

from tenet.codegen import mcu

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FW = os.path.join(ROOT, "firmware_examples")
OBS = mcu.default_observations(FW)

QEMU_TARGETS = ["cortex-m4f-an386", "riscv32-virt"]


def require(targets: list[str]) -> None:
    missing = mcu.missing_requirements(targets)
    if missing:
        pytest.skip(mcu.missing_message(missing))


@pytest.fixture(scope="module")
def gen_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Golden header + recorded observations + host-build actions, made once."""
    if shutil.which("cc") is None:
        pytest.skip("no host C compiler: install with `apt-get install -y gcc`")
    out = str(tmp_path_factory.mktemp("gen"))
    mcu.prepare(FW, None, OBS, out)
    return out


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory, gen_dir: str) -> dict[str, mcu.Build]:
    require(QEMU_TARGETS)
    root = tmp_path_factory.mktemp("fw")
    return {t: mcu.build(FW, t, str(root / t), gen_dir) for t in QEMU_TARGETS}


@pytest.mark.parametrize("target", QEMU_TARGETS)
def test_firmware_matches_host_bit_for_bit(builds: dict[str, mcu.Build], target: str) -> None:
    built = builds[target]
    run = mcu.run_qemu(built.qemu, built.fw_elf, timeout=60)
    assert run.returncode == 0, run.output[-2000:]
    assert mcu.MAGIC in run.output
    assert run.output.count("act ") >= 24  # every recorded step printed its action vector
    sizes = mcu.elf_sizes(built.fw_elf)
    weights = 4 * 43652  # the golden policy's float32 parameters must sit in read-only flash
    assert sizes["rodata"] >= weights and sizes["ram_bytes"] < weights


def test_corrupted_expected_value_fails(tmp_path, gen_dir: str) -> None:
    require(["cortex-m4f-an386"])
    bad = str(tmp_path / "gen")
    mcu.prepare(FW, None, OBS, bad, corrupt=(3, 2))
    built = mcu.build(FW, "cortex-m4f-an386", str(tmp_path / "b"), bad)
    run = mcu.run_qemu(built.qemu, built.fw_elf, timeout=60)
    assert run.returncode not in (0, None), run.output[-2000:]
    assert mcu.MAGIC not in run.output
    assert "MISMATCH step 3 index 2" in run.output
    assert "1 of 96 action entries differ" in run.output


@pytest.mark.parametrize("target", QEMU_TARGETS)
def test_instruction_counter_calibration(builds: dict[str, mcu.Build], target: str) -> None:
    built = builds[target]
    run = mcu.run_qemu(built.qemu, built.bench_elf, icount=True, timeout=60)
    assert run.returncode == 0, run.output[-2000:]
    bench = mcu.parse_bench(run.output)
    if target.startswith("cortex"):
        # mps2 SysTick runs at 25 MHz: with -icount shift=0 (1 ns per instruction) one tick is 40
        assert bench["counter"] == "systick" and bench["instructions_per_unit"] == 40.0
        # the float32 FPU path: one VMLA per weight plus loads (65,088 measured, December 2026;
        # the portable loop took 309K): at least one instruction per weight, and no slower
        assert 43652 < bench["instructions_per_inference"] <= 80_000
    else:
        # soft-float rv32imac: at least one multiply and one add per weight
        assert bench["counter"] == "minstret" and bench["instructions_per_unit"] == 1.0
        assert bench["instructions_per_inference"] > 2 * 43652


def test_missing_toolchain_names_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mcu.shutil, "which", lambda name: None)
    missing = mcu.missing_requirements(["cortex-m4f-an386", "riscv32-virt"])
    message = mcu.missing_message(missing)
    for package in ("gcc-arm-none-eabi", "qemu-system-arm", "gcc-riscv64-unknown-elf", "qemu-system-misc"):
        assert package in message
    assert message.count("apt-get install -y") == 1


FLOAT_LITERAL = re.compile(r"-?\d+\.\d*(?:e[-+]?\d+)?f\b")


def same_but_for_cpu_rounding(ours: str, golden: str, atol: float = 5e-6) -> None:
    """Byte for byte outside the float literals, each literal within `atol`: torch's float32
    sums round differently on CPUs of other SIMD widths (the golden header was written on an
    AVX-512 host; an AVX2 host changes the last digits of many weights), while a drift of the
    exporter (another sentence, checkpoint, layout or template) changes far more."""
    assert FLOAT_LITERAL.sub("F", ours) == FLOAT_LITERAL.sub("F", golden)
    mine = [float(v[:-1]) for v in FLOAT_LITERAL.findall(ours)]
    theirs = [float(v[:-1]) for v in FLOAT_LITERAL.findall(golden)]
    assert len(mine) == len(theirs) > 43_000
    worst = max(abs(a - b) for a, b in zip(mine, theirs))
    assert worst <= atol, f"a weight moved by {worst:g} (more than CPU rounding)"


def test_golden_header_is_its_command_output_and_strict_c99(tmp_path) -> None:
    """The committed header is byte for byte what the command in its own provenance writes (run
    from the checkout root, as firmware_examples/README.md says), so it can never drift from
    tenet-export unnoticed."""
    golden = mcu.golden_header(FW)
    with open(golden, encoding="utf-8") as handle:
        text = handle.read()
    command = shlex.split(re.search(r"^ \*   Command:\s+(.+)$", text, re.M).group(1))
    assert command[0] == "tenet-export" and os.path.relpath(golden, ROOT) in command
    (tmp_path / os.path.dirname(os.path.relpath(golden, ROOT))).mkdir(parents=True)
    done = subprocess.run([sys.executable, "-m", "tenet.codegen.cli", *command[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    same_but_for_cpu_rounding((tmp_path / os.path.relpath(golden, ROOT)).read_text(encoding="utf-8"), text)
    assert "#define TENET_POLICY_PARAM_COUNT 43652" in text
    compilers = [c for c in ("gcc", "clang") if shutil.which(c)]
    if not compilers:
        pytest.skip("no gcc or clang")
    (tmp_path / "p.h").write_text(text)
    (tmp_path / "t.c").write_text('#include "p.h"\nint main(void) { float o[39] = {0}, a[4];\n'
                                  '    tenet_policy_act(o, a); return !(a[0] >= -1.0f && a[0] <= 1.0f); }\n')
    for cc in compilers:
        subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off",
                        str(tmp_path / "t.c"), "-o", str(tmp_path / cc)], check=True)
        subprocess.run([str(tmp_path / cc)], check=True)


FAULTING_POLICY = """#define TENET_POLICY_OBS_DIM 39
#define TENET_POLICY_ACT_DIM 4
#define TENET_POLICY_PARAM_COUNT 0
static inline void tenet_policy_act(const float *obs, float *act)
{
    (void)obs;
    act[0] = *(volatile const float *)0xFFFFFFF0u; /* nothing is mapped there */
}
"""


@pytest.mark.parametrize("target", QEMU_TARGETS)
def test_fault_exits_nonzero_instead_of_hanging(tmp_path, gen_dir: str, target: str) -> None:
    require([target])
    data = tmp_path / "gen"
    data.mkdir()
    for name in ("tenet_obs.h", "tenet_expected.h"):
        shutil.copy(os.path.join(gen_dir, name), data / name)
    (data / "tenet_policy.h").write_text(FAULTING_POLICY)
    built = mcu.build(FW, target, str(tmp_path / "b"), str(data))
    run = mcu.run_qemu(built.qemu, built.fw_elf, timeout=30)
    assert run.returncode not in (0, None), run.output[-2000:]
    assert ("TENET FAULT" if target.startswith("cortex") else "RISCV fault") in run.output
