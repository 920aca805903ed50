"""`tenet-bench mcu` through its real entry point: an int8 header on the Cortex-M4F target under
QEMU gives a complete JSON report (bit-exact, sizes, instruction count) and a labelled table.
Instruction counts under `-icount shift=0` are deterministic, so the DSP-path budgets are checked,
for the default int8 layout and for --mcu-layout speed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tenet.codegen import mcu

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FW = os.path.join(ROOT, "firmware_examples")


def test_bench_mcu_int8_cortex_m4(tmp_path):
    missing = mcu.missing_requirements(["cortex-m4f-an386"])
    if missing:
        pytest.skip(mcu.missing_message(missing))
    from tenet.checkpoint import random_checkpoint

    ck = random_checkpoint(tmp_path / "r.safetensors", suite="mt10")
    cal = np.random.default_rng(0).normal(size=(200, 39)).astype(np.float32)
    np.save(tmp_path / "cal.npy", cal)
    out = tmp_path / "mcu.json"
    proc = subprocess.run(
        [sys.executable, "-m", "tenet.codegen.bench", "mcu", "--sentence", "reach the goal", "--precision", "int8",
         "--checkpoint", str(ck), "--calibration", str(tmp_path / "cal.npy"), "--targets", "cortex-m4f-an386",
         "--build", str(tmp_path / "build"), "--firmware-dir", FW, "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "instructions/inference (QEMU), not cycles" in proc.stdout
    (row,) = json.loads(out.read_text())["targets"]
    assert row["ok"] and row["min_ok"] and row["precision"] == "int8"
    # blocked SXTB16 + SMLAD path: 66,830 measured (December 2026); one output at a time took ~99K,
    # the portable loop ~230K
    assert row["instructions_per_inference"] <= 75_000
    assert row["min_flash_bytes"] <= 64 * 1024  # complete no-libc image
    assert row["flash_text_rodata_bytes"] == row["text"] + row["rodata"]
    assert row["ram_with_stack_bytes"] == row["data"] + row["bss"] + row["stack_main_bytes"]


def test_bench_mcu_int8_speed_layout_cortex_m4(tmp_path):
    """--mcu-layout speed (int16 weights, no SXTB16): bit-exact on Cortex-M4F under QEMU, within its
    instruction budget, and its flash cost is the 43,520 widened weights."""
    missing = mcu.missing_requirements(["cortex-m4f-an386"])
    if missing:
        pytest.skip(mcu.missing_message(missing))
    from tenet.checkpoint import random_checkpoint
    from tenet.codegen import emit_c, quantize
    from tenet.codegen.instantiate import instantiate, load
    from _helpers import unit

    policy = instantiate(load(random_checkpoint(tmp_path / "r.safetensors", suite="mt10")), "reach the goal",
                         embedding=unit(0))
    q = quantize.quantize_supplied(policy, np.random.default_rng(0).normal(size=(200, 39)).astype(np.float32))
    rows = {}
    for layout in ("speed", "size"):
        header = tmp_path / f"{layout}.h"
        header.write_text(emit_c.render_header(q, filename="tenet_policy.h", command="pytest", precision="int8",
                                               mcu_layout=layout))
        out = tmp_path / f"{layout}.json"
        proc = subprocess.run(
            [sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", str(header), "--targets",
             "cortex-m4f-an386", "--build", str(tmp_path / f"build-{layout}"), "--firmware-dir", FW,
             "--json", str(out)],
            capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        (rows[layout],) = json.loads(out.read_text())["targets"]
        assert rows[layout]["ok"] and rows[layout]["min_ok"]
    speed, size = rows["speed"], rows["size"]
    assert speed["instructions_per_inference"] <= 55_000  # 47,420 measured (December 2026); the target was 60K
    assert speed["instructions_per_inference"] < 0.75 * size["instructions_per_inference"]
    assert speed["rodata"] - size["rodata"] == 43_520  # one more byte per stored weight, nothing else


def test_bench_mcu_bad_input(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", str(tmp_path / "none.h")],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)  # ./firmware_examples: the default
    assert proc.returncode == 2 and "no such header" in proc.stderr
    bad = tmp_path / "x.h"
    bad.write_text("static inline void other_act(const float *obs, float *act)\n")
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", str(bad)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and "named tenet_policy" in proc.stderr


def test_bench_mcu_outside_a_checkout_asks_for_the_firmware_dir(tmp_path):
    """The installed package carries no board sources: without firmware_examples/ one line says so."""
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", "x.h"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "firmware_examples/" in lines[0] and "--firmware-dir" in lines[0]
