"""`tenet-bench hz` smoke test: the real entry point with tiny budgets writes a complete JSON."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest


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
    assert result["two_cores"]["note"] in proc.stdout
    machine = result["machine"]
    assert machine["cpu"] and machine["cpu"] in proc.stdout and isinstance(machine["isa_flags"], list)
    assert "ISA: " in proc.stdout and all(f in proc.stdout for f in machine["isa_flags"])
    for name in ("C float32, C loop", "C int8, C loop"):
        assert rows[name]["path"] and rows[name]["path"] in proc.stdout
    if {"avx512_vnni", "avx2"} <= set(machine["isa_flags"]):  # an AVX-512 host also times the AVX2 path
        assert rows["C int8, AVX2 build"]["path"] == "avx2" and rows["C int8, AVX2 build"]["us_per_call"] > 0
        assert rows["C float32, AVX2 build"]["path"] == "simd 8 floats"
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


FAKE_BENCH = """#!{python}
import json, os, sys
with open(os.path.join({folder!r}, str(os.getpid())), "w") as f:
    json.dump(sorted(os.sched_getaffinity(0)), f)
print(json.dumps({{"us_per_call_median": 2.0}}))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no sched_setaffinity on this OS")
def test_two_loops_run_pinned_to_distinct_cores(tmp_path):
    """Each loop's process is pinned to its own core from its start; with one allowed core (as
    under `taskset -c 0`) both share it and the note says so instead of "total of both cores"."""
    from tenet.codegen import bench

    folder = tmp_path / "seen"
    folder.mkdir()
    exe = tmp_path / "fake_bench"
    exe.write_text(FAKE_BENCH.format(python=sys.executable, folder=str(folder)))
    exe.chmod(0o755)
    mine = os.sched_getaffinity(0)
    allowed = sorted(mine)
    if len(allowed) >= 2:
        two = bench.c_two_cores(exe, 1, 1)
        seen = sorted(json.loads(f.read_text()) for f in folder.iterdir())
        assert seen == [[allowed[0]], [allowed[1]]] and two["distinct_cores"] and two["cores"] == allowed[:2]
        assert two["note"].startswith(f"pinned to cores {allowed[0]} and {allowed[1]}") and "both cores" in two["note"]
        assert two["hz_total"] == pytest.approx(1e6)
        assert os.sched_getaffinity(0) == mine  # the parent is unpinned again
        for f in folder.iterdir():
            f.unlink()
    os.sched_setaffinity(0, {allowed[-1]})  # what `taskset -c N` does
    try:
        one = bench.c_two_cores(exe, 1, 1)
    finally:
        os.sched_setaffinity(0, mine)
    seen = [json.loads(f.read_text()) for f in folder.iterdir()]
    assert seen == [[allowed[-1]], [allowed[-1]]] and not one["distinct_cores"]
    assert one["note"] == f"only core {allowed[-1]} allowed: both loops share it, total of that one core"
    assert one["hz_total"] == pytest.approx(5e5)  # one core's rate, not the sum of two
    assert "both cores" not in bench.format_table(_result(one))


def _result(two: dict) -> dict:
    """A minimal hz result around a two_cores entry (what format_table reads)."""
    return {"policy": {"architecture": "39-256-128-4 relu MLP", "param_count": 1, "weight_bytes": 4,
                       "sentence": "s", "nearest_task": "t"},
            "machine": {"cpu": "Some CPU", "isa_flags": ["avx2", "fma"], "compiler_flags": "-O3"},
            "rows": {"C int8, AVX2 build": {"us_per_call": 0.5, "hz": 2e6, "x_eager": 200.0, "path": "avx2"}},
            "two_cores": two}


def test_table_names_cpu_isa_and_kernel_paths():
    from tenet.codegen import bench

    table = bench.format_table(_result({"us_per_call_each": [1.0, 1.0], "hz_total": 2e6,
                                        "note": "pinned to cores 0 and 1: total of both cores"}))
    assert "machine: Some CPU" in table and "ISA: avx2 fma;" in table
    assert "C int8, AVX2 build" in table and table.split("C int8, AVX2 build")[1].split("\n")[0].endswith("avx2")
    assert "(pinned to cores 0 and 1: total of both cores)" in table
    assert set(bench.isa_flags()) <= set(bench.ISA_FLAGS)


def test_bench_hz_baseline_rows(tmp_path):
    """`--baseline CKPT` (repeatable) adds per-step rows for DT, Prompt-DT and Prompt-DT-HN (tiny
    random models) to the same run, with parameters and weight bytes, in the table and the JSON."""
    from tenet.baselines.checkpoint import random_baseline
    from tenet.checkpoint import random_checkpoint

    ck = random_checkpoint(tmp_path / "r.safetensors", suite="mt10")
    small = {"n_layer": 1, "n_embd": 16}
    paths = [random_baseline(tmp_path / "dt.safetensors", "dt", n_head=2, **small),
             random_baseline(tmp_path / "pdt.safetensors", "prompt-dt", n_head=2, **small),
             random_baseline(tmp_path / "hn.safetensors", "prompt-dt-hn", cond_dim=8, **small)]
    out = tmp_path / "hz.json"
    argv = [sys.executable, "-m", "tenet.codegen.bench", "hz", "--checkpoint", str(ck), "--calls", "20",
            "--repeats", "2", "--sim-steps", "0", "--json", str(out)]
    for p in paths:
        argv += ["--baseline", str(p)]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    baseline = {name: r for name, r in rows.items() if "param_count" in r}
    assert set(baseline) == {"DT (custom), PyTorch eager", "Prompt-DT (custom), PyTorch eager",
                             "Prompt-DT-HN (custom) MLP, PyTorch eager", "Prompt-DT-HN (custom) full, PyTorch eager"}
    for name, r in baseline.items():
        assert r["us_per_call"] > 0 and r["hz"] > 0 and r["weight_bytes"] == 4 * r["param_count"] > 0
        line = next(line for line in proc.stdout.splitlines() if line.startswith(name))
        assert f"{r['param_count']:,} params" in line and f"{r['weight_bytes']:,} B" in line
    assert "K=20 steps + a 5-step prompt" in baseline["Prompt-DT (custom), PyTorch eager"]["per_step"]
    assert baseline["Prompt-DT-HN (custom) MLP, PyTorch eager"]["policy_param_count"] == 43_652  # 39-256-128-4
    assert "PyTorch eager (1 thread)" in rows and "C float32, C loop" in rows  # TeNet's rows, same run


def test_bench_refuses_a_bad_baseline_before_any_work(random_ckpt, capsys):
    from tenet.codegen import bench

    with pytest.raises(SystemExit) as exit_info:
        bench.main(["hz", "--baseline", str(random_ckpt)])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_info.value.code == 2 and len(lines) == 1 and "is a TeNet checkpoint, not a baseline" in lines[0]
