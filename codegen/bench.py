"""`tenet-bench hz`: control frequency of one instantiated policy, every backend in one run.

Batch 1, one core, median of many timed repeats after warm-up (DESIGN §3.4):
  C float32 in a C loop (runtime_c/harness/policy_bench.c), the same through cffi, PyTorch eager
  (1 thread), TorchScript, ONNX Runtime (1 intra/inter-op thread); closed-loop Hz with MuJoCo
  stepping a Meta-World env (policy + simulation); and the C loop on both cores at once (two
  independent processes). Prints a table and, with --json, writes every number.

Subcommands: `hz` now; `mcu` (firmware cycle counts) is added by the firmware work.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from tenet.errors import TenetError

PROG = "tenet-bench"
DEFAULT_SENTENCE = "pick the puck and place it"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Benchmarks of exported TeNet policies.")
    sub = p.add_subparsers(dest="command", required=True)
    hz = sub.add_parser("hz", help="inference calls per second on this machine, every backend side by side")
    hz.add_argument("--checkpoint", default="mt50", help="shipped checkpoint name or path (default mt50)")
    hz.add_argument("--encoder", default=None, help="local directory of the checkpoint's encoder")
    hz.add_argument("--sentence", default=DEFAULT_SENTENCE, help=f"task sentence (default: {DEFAULT_SENTENCE!r})")
    hz.add_argument("--calls", type=int, default=2000, help="calls per timed repeat for Python backends (default 2000)")
    hz.add_argument("--repeats", type=int, default=15, help="timed repeats per backend; the median is reported")
    hz.add_argument("--sim-steps", type=int, default=1000, help="MuJoCo steps for the closed-loop figures (0: skip)")
    hz.add_argument("--json", default=None, help="write all results to this JSON file")
    return p


def median_us(fn: Callable[[], object], calls: int, repeats: int, warmup: int | None = None) -> dict:
    """Median (and min/max) µs per call over `repeats` timed loops of `calls` calls."""
    for _ in range(warmup if warmup is not None else max(calls // 4, 50)):
        fn()
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        per_call.append((time.perf_counter_ns() - t0) / calls / 1000.0)
    return {"us_per_call": statistics.median(per_call), "us_min": min(per_call), "us_max": max(per_call),
            "calls": calls, "repeats": repeats}


def c_loop(bench_exe: Path, calls: int = 20000, repeats: int = 50) -> dict:
    out = subprocess.run([str(bench_exe), str(calls), str(repeats)], capture_output=True, text=True, check=True).stdout
    r = json.loads(out)
    return {"us_per_call": r["us_per_call_median"], "us_min": r["us_per_call_min"], "us_max": r["us_per_call_max"],
            "calls": calls, "repeats": repeats}


def c_two_cores(bench_exe: Path, calls: int = 20000, repeats: int = 50) -> dict:
    """Two independent control loops at once (the machine has 2 cores): per-loop and total Hz."""
    procs = [subprocess.Popen([str(bench_exe), str(calls), str(repeats)], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [json.loads(p.communicate()[0]) for p in procs]
    us = [o["us_per_call_median"] for o in outs]
    return {"us_per_call_each": us, "hz_each": [1e6 / u for u in us], "hz_total": sum(1e6 / u for u in us)}


def closed_loop(policy_fn: Callable[[np.ndarray], np.ndarray], env, steps: int, act_dim: int) -> dict:
    """Steps per second of policy + env.step, and of env.step alone (zero action), same env."""
    def run(use_policy: bool) -> float:
        obs, _ = env.reset(seed=0)
        zero = np.zeros(act_dim)
        t0, n = time.perf_counter(), 0
        while n < steps:
            a = policy_fn(obs) if use_policy else zero
            obs, _, terminated, truncated, _ = env.step(a)
            n += 1
            if terminated or truncated or getattr(env, "elapsed_steps", 0) >= 499:
                obs, _ = env.reset(seed=n)
        return n / (time.perf_counter() - t0)

    run(True)  # warm-up: first contacts, caches
    with_policy, sim_only = run(True), run(False)
    return {"hz_policy_and_sim": with_policy, "hz_sim_only": sim_only, "steps": steps}


def hz(args) -> dict:
    from tenet.cli import limit_threads

    limit_threads(1)
    import torch

    from tenet.codegen import cpolicy
    from tenet.codegen.emit_c import render_header
    from tenet.codegen.emit_onnx import onnx_bytes, ort_session
    from tenet.codegen.instantiate import instantiate, load

    if args.calls < 1 or args.repeats < 1:
        raise TenetError("--calls and --repeats must be >= 1")
    ckpt = load(args.checkpoint)
    policy = instantiate(ckpt, args.sentence, encoder=args.encoder, prog=PROG)
    spec = policy.spec
    rng = np.random.default_rng(0)
    obs_table = (policy.obs_mean + policy.obs_std * rng.normal(size=(64, spec.obs_dim))).astype(np.float32)

    with tempfile.TemporaryDirectory() as tmp:
        header = Path(tmp) / "tenet_policy.h"
        header.write_text(render_header(policy, filename=header.name, command=f"{PROG} hz"), encoding="utf-8")
        bench_exe = cpolicy.build(header, "bench")
        cpol = cpolicy.load_header(header)

    rows: dict[str, dict] = {}
    c_calls = max(args.calls * 10, 1000)
    c_rep = min(max(args.repeats * 3, 5), 1000)
    rows["C float32, C loop"] = c_loop(bench_exe, c_calls, c_rep)

    state = {"k": 0}

    def next_obs() -> np.ndarray:
        state["k"] = (state["k"] + 1) & 63
        return obs_table[state["k"]]

    rows["C float32, cffi"] = median_us(lambda: cpol(next_obs()), args.calls, args.repeats)

    tp = policy.torch_policy().eval()
    obs_t = [torch.from_numpy(o[None].copy()) for o in obs_table]

    def eager():
        state["k"] = (state["k"] + 1) & 63
        with torch.inference_mode():
            return tp(obs_t[state["k"]])

    rows["PyTorch eager (1 thread)"] = median_us(eager, args.calls, args.repeats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with torch.inference_mode():
            scripted = torch.jit.freeze(torch.jit.script(tp))

    def script():
        state["k"] = (state["k"] + 1) & 63
        with torch.inference_mode():
            return scripted(obs_t[state["k"]])

    rows["TorchScript (frozen)"] = median_us(script, args.calls, args.repeats)
    sess = ort_session(onnx_bytes(policy), threads=1)
    feeds = [{"obs": o[None].copy()} for o in obs_table]

    def ort_run():
        state["k"] = (state["k"] + 1) & 63
        return sess.run(None, feeds[state["k"]])

    rows["ONNX Runtime (1 thread)"] = median_us(ort_run, args.calls, args.repeats)

    eager_us = rows["PyTorch eager (1 thread)"]["us_per_call"]
    for r in rows.values():
        r["hz"] = 1e6 / r["us_per_call"]
        r["x_eager"] = eager_us / r["us_per_call"]

    result = {
        "policy": {
            "sentence": policy.sentence, "checkpoint": str(policy.checkpoint_path),
            "checkpoint_sha256": policy.checkpoint_sha256, "suite": policy.suite,
            "architecture": spec.describe(), "param_count": spec.param_count,
            "weight_bytes": 4 * spec.param_count, "nearest_task": policy.nearest.task,
        },
        "machine": {"cpu": _cpu_name(), "python": platform.python_version(), "torch": torch.__version__,
                    "compiler_flags": " ".join(cpolicy.HOST_FLAGS), "cores": os.cpu_count()},
        "rows": rows,
        "two_cores": c_two_cores(bench_exe, c_calls, c_rep),
    }
    if args.sim_steps > 0:
        result["closed_loop"] = _closed_loop_all(policy, cpol, tp, args.sim_steps)
    return result


def _closed_loop_all(policy, cpol, tp, steps: int) -> dict:
    from tenet.suites import get_suite

    suite = get_suite(policy.suite)
    task = policy.nearest.task if policy.nearest.task in suite.task_names else suite.task_names[0]
    env = suite.make_env(task, "test", 0)
    out = {"task": task}
    out["C float32 (cffi)"] = closed_loop(cpol, env, steps, policy.spec.act_dim)
    out["PyTorch eager"] = closed_loop(tp.act, env, steps, policy.spec.act_dim)
    return out


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def format_table(result: dict) -> str:
    p = result["policy"]
    lines = [
        f"policy: {p['architecture']}, {p['param_count']:,} parameters, {p['weight_bytes']:,} weight bytes (float32)",
        f"sentence: {p['sentence']!r}  (nearest training task {p['nearest_task']})",
        f"machine: {result['machine']['cpu']}, batch 1, one core, median of repeats",
        "",
        f"{'backend':<28}{'us/call':>10}{'Hz':>12}{'x eager':>9}",
    ]
    for name, r in result["rows"].items():
        lines.append(f"{name:<28}{r['us_per_call']:>10.2f}{r['hz']:>12,.0f}{r['x_eager']:>9.1f}")
    two = result["two_cores"]
    lines.append(f"{'C float32, 2 loops at once':<28}{'/'.join(f'{u:.2f}' for u in two['us_per_call_each']):>10}"
                 f"{two['hz_total']:>12,.0f}   (total of both cores)")
    if "closed_loop" in result:
        cl = result["closed_loop"]
        lines.append("")
        lines.append(f"closed loop, MuJoCo Meta-World {cl['task']} (policy + env.step), steps/s:")
        for name in ("C float32 (cffi)", "PyTorch eager"):
            r = cl[name]
            lines.append(f"  {name:<26}{r['hz_policy_and_sim']:>10,.0f}   (sim alone {r['hz_sim_only']:,.0f})")
    return "\n".join(lines)


def _main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "hz":
        result = hz(args)
        print(format_table(result))
        if args.json:
            from tenet.codegen.cli import check_output, write_atomic

            out = check_output(Path(args.json))
            write_atomic(out, (json.dumps(result, indent=2, sort_keys=False) + "\n").encode())
            print(f"wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> None:
    from tenet.cli import run_main

    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
