"""`tenet-bench hz` smoke test: the real entry point with tiny budgets writes a complete JSON."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys


def test_bench_hz_smoke(tmp_path):
    from tenet.checkpoint import random_checkpoint

    ck = random_checkpoint(tmp_path / "r.safetensors", suite="mt10")
    out = tmp_path / "hz.json"
    proc = subprocess.run(
        [sys.executable, "-m", "tenet.codegen.bench", "hz", "--checkpoint", str(ck), "--calls", "50",
         "--repeats", "3", "--sim-steps", "30", "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    rows = result["rows"]
    for name in ("C float32, C loop", "C float32, cffi", "PyTorch eager (1 thread)", "TorchScript (frozen)",
                 "ONNX Runtime (1 thread)"):
        assert rows[name]["us_per_call"] > 0 and rows[name]["hz"] > 0
        assert name in proc.stdout
    assert result["policy"]["param_count"] == 43652 and result["policy"]["weight_bytes"] == 174608
    assert len(result["two_cores"]["hz_each"]) == 2
    assert result["closed_loop"]["C float32 (cffi)"]["hz_policy_and_sim"] > 0
    # the C loop beats eager PyTorch even on a loaded machine (measured ~20-50x)
    assert rows["C float32, C loop"]["x_eager"] > 3


def test_bench_without_a_command_shows_the_commands():
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[0].startswith("usage: tenet-bench")
    listed = {line.split()[0] for line in lines if line.startswith("    ") and line.split()}
    assert {"hz", "mcu"} <= listed, proc.stderr  # each command with what it measures
    assert lines[-1].startswith("tenet-bench: error: ") and "hz" in lines[-1] and "mcu" in lines[-1]


def test_bench_json_output_is_checked_before_any_work(tmp_path):
    """A --json that cannot be written fails at once (not after the benchmark), and a FIFO stays."""
    os.mkfifo(tmp_path / "fifo.json")
    for bad, message in (("out.json/", "directory"), ("fifo.json", "not a regular file"),
                         ("nodir/out.json", "does not exist")):
        proc = subprocess.run([sys.executable, "-m", "tenet.codegen.bench", "hz", "--json", bad], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60)
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], (bad, proc.stderr)
    assert stat.S_ISFIFO(os.lstat(tmp_path / "fifo.json").st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo.json"]
