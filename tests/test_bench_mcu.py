"""`tenet-bench mcu` through its real entry point: an int8 header on the Cortex-M4F target under
QEMU gives a complete JSON report (bit-exact, sizes, instruction count) and a labelled table.
Instruction counts under `-icount shift=0` are deterministic, so the DSP-path budget is checked."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

TOOLS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "firmware_examples", "tools")
sys.path.insert(0, TOOLS)
import tenet_fw  # noqa: E402


def test_bench_mcu_int8_cortex_m4(tmp_path):
    missing = tenet_fw.missing_requirements(["cortex-m4f-an386"])
    if missing:
        pytest.skip(tenet_fw.missing_message(missing))
    from tenet.checkpoint import random_checkpoint

    ck = random_checkpoint(tmp_path / "r.safetensors", suite="mt10")
    cal = np.random.default_rng(0).normal(size=(200, 39)).astype(np.float32)
    np.save(tmp_path / "cal.npy", cal)
    out = tmp_path / "mcu.json"
    proc = subprocess.run(
        [sys.executable, "-m", "tenet.codegen.bench", "mcu", "--sentence", "reach the goal", "--precision", "int8",
         "--checkpoint", str(ck), "--calibration", str(tmp_path / "cal.npy"), "--targets", "cortex-m4f-an386",
         "--build", str(tmp_path / "build"), "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "instructions/inference (QEMU), not cycles" in proc.stdout
    (row,) = json.loads(out.read_text())["targets"]
    assert row["ok"] and row["min_ok"] and row["precision"] == "int8"
    assert row["instructions_per_inference"] <= 150_000  # SXTB16 + SMLAD path (portable: ~230K)
    assert row["min_flash_bytes"] <= 64 * 1024  # complete no-libc image
    assert row["flash_text_rodata_bytes"] == row["text"] + row["rodata"]
    assert row["ram_with_stack_bytes"] == row["data"] + row["bss"] + row["stack_main_bytes"]


def test_bench_mcu_bad_input(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", str(tmp_path / "none.h")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no such header" in proc.stderr
    bad = tmp_path / "x.h"
    bad.write_text("static inline void other_act(const float *obs, float *act)\n")
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "mcu", "--header", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "named tenet_policy" in proc.stderr
