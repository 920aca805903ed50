"""`tenet-bench hz`: control frequency of one instantiated policy, every backend in one run.

Batch 1, one core, median of many timed repeats after warm-up (DESIGN §3.4):
  C float32 in a C loop (runtime_c/harness/policy_bench.c), the same through cffi, PyTorch eager
  (1 thread), TorchScript, ONNX Runtime (1 intra/inter-op thread); closed-loop Hz with MuJoCo
  stepping a Meta-World env (policy + simulation); and the C loop on two cores at once (two
  independent processes, each pinned to its own allowed core by os.sched_setaffinity; where only
  one core is allowed, e.g. under `taskset -c 0`, both share it and the table says so). Each C
  row names the kernel path its build took (host.kernel_path); on x86 with AVX-512 the AVX2
  (-mavx2 -mfma -mno-avx512f) and AVX-VNNI builds get rows of their own, so the paths of
  AVX2-only hosts are measured here too. The table header and the JSON carry the CPU model and
  its ISA flags. Prints a table and, with --json, writes every number.

`hz --baseline CKPT` (repeatable) adds a row per tenet-baseline checkpoint (tenet/baselines/: DT,
Prompt-DT, Prompt-DT-HN) in the same run: PyTorch eager, batch 1, one thread, one control step per
call, with its parameter count and weight bytes. DT and Prompt-DT run from a full context (K steps
and the prompt: one forward pass over all their tokens, as in a rollout); Prompt-DT-HN gets two
rows: its generated MLP alone (weights generated once per episode) and prompt encoder +
hypernetwork + MLP on every step.

`hz` also times the int8 header (C loop and cffi), calibrated on the instructed task's expert
states (or, where the checkpoint's suite cannot provide them, on the benchmark's own synthetic
observations, which only changes the scales, not the speed).

`tenet-bench mcu`: per firmware target and precision, flash (.text + .rodata), RAM (.data + .bss +
stack) and instructions per inference counted by QEMU (not cycles), from the real ELF images built
from a source checkout's firmware_examples/ (tenet.codegen.mcu; --firmware-dir says where).

Heavy modules (torch, the exporter's instantiate, the dataset) are imported once the command
line has been parsed and checked.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from tenet.cli import limit_threads, options, printable, run_main
from tenet.cli.options import option
from tenet.codegen import host, mcu, quantize
from tenet.codegen.cli import load_calibration, quantize_all
from tenet.codegen.emit_c import render_header
from tenet.errors import TenetError
from tenet.paths import check_output_path, write_atomic
from tenet.suites import get_suite

PROG = "tenet-bench"
DEFAULT_SENTENCE = "pick the puck and place it"


@dataclass
class HzOptions:
    """tenet-bench hz."""

    checkpoint: str = option("mt50", "shipped checkpoint name or path (default mt50)")
    encoder: str | None = option(None, "local directory of the checkpoint's encoder")
    sentence: str = option(DEFAULT_SENTENCE, f"task sentence (default: {DEFAULT_SENTENCE!r})")
    calls: int = option(2000, "calls per timed repeat for Python backends (default 2000)")
    repeats: int = option(15, "timed repeats per backend; the median is reported")
    sim_steps: int = option(1000, "MuJoCo steps for the closed-loop figures (0: skip)")
    baseline: list[str] = option([], "a tenet-baseline checkpoint to time beside TeNet (repeatable)", action="append",
                                 metavar="CKPT")
    json: str | None = option(None, "write all results to this JSON file")


@dataclass
class McuOptions:
    """tenet-bench mcu."""

    header: str | None = option(None, "a tenet-export header (its name must be tenet_policy)", group="what")
    sentence: str | None = option(None, f"export this sentence (default: {DEFAULT_SENTENCE!r})", group="what")
    precision: str | None = option(None, "with --sentence: one precision (default: both)", choices=("f32", "int8"))
    checkpoint: str = option("mt50", "with --sentence: checkpoint name or path (default mt50)")
    encoder: str | None = option(None, "local directory of the checkpoint's encoder")
    calibration: str | None = option(None, "int8: calibration observations", metavar="OBS.npy")
    targets: str | None = option(None, "comma-separated firmware targets (default: all)")
    build: str | None = option(None, "build directory (default: build/firmware-bench)")
    firmware_dir: str | None = option(
        None, "the firmware_examples/ folder of a source checkout (default: ./firmware_examples)", metavar="DIR")
    json: str | None = option(None, "write all results to this JSON file")


COMMANDS = {
    "hz": (HzOptions, "inference calls per second on this machine, every backend side by side"),
    "mcu": (McuOptions, "flash, RAM and instructions per inference on the firmware targets (QEMU)"),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Benchmarks of exported TeNet policies.",
                                epilog=f"{PROG} COMMAND --help shows the options of one command")
    sub = p.add_subparsers(dest="command", title="commands", metavar="COMMAND")
    for name, (cls, summary) in COMMANDS.items():
        options.add_options(sub.add_parser(name, help=summary, description=summary), cls)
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


def allowed_cores() -> list[int]:
    """The cores this process may run on (taskset / cgroups), or [] where the OS does not say."""
    getaffinity = getattr(os, "sched_getaffinity", None)
    return sorted(getaffinity(0)) if getaffinity is not None else []


def _spawn_on(cmd: list[str], core: int | None) -> subprocess.Popen:
    """Start `cmd` with its affinity set to `core` from its first instruction: this thread pins
    itself, forks (the child inherits the mask) and unpins (no preexec_fn, which is unsafe with
    threads)."""
    if core is None:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    mine = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {core})
    try:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    finally:
        os.sched_setaffinity(0, mine)


def c_two_cores(bench_exe: Path, calls: int = 20000, repeats: int = 50) -> dict:
    """Two independent control loops at once, each pinned to its own allowed core: per-loop and
    total Hz. With one allowed core both loops run on it (and `note` says the total is one
    core's); without sched_setaffinity (not Linux) they are not pinned."""
    allowed = allowed_cores()
    pin = hasattr(os, "sched_setaffinity") and len(allowed) >= 1
    cores: list[int | None] = ([allowed[0], allowed[1]] if len(allowed) >= 2 else [allowed[0]] * 2) if pin else [None] * 2
    procs = [_spawn_on([str(bench_exe), str(calls), str(repeats)], core) for core in cores]
    outs = [json.loads(p.communicate()[0]) for p in procs]
    us = [o["us_per_call_median"] for o in outs]
    total = sum(1e6 / u for u in us)
    if pin and len(allowed) >= 2:
        note = f"pinned to cores {cores[0]} and {cores[1]}: total of both cores"
    elif pin:
        # The loops time-share the core in slices longer than one timed window, so each median is
        # an unshared stretch: the core's total is one loop's rate, not the sum.
        note = f"only core {cores[0]} allowed: both loops share it, total of that one core"
        total = 1e6 / statistics.mean(us)
    else:
        note = "not pinned (no sched_setaffinity here): total of both loops"
    return {"us_per_call_each": us, "hz_each": [1e6 / u for u in us], "hz_total": total,
            "cores": cores, "allowed_cores": allowed, "pinned": pin, "distinct_cores": pin and len(allowed) >= 2,
            "note": note}


# ISA extensions worth naming next to a speed figure (Linux /proc/cpuinfo spellings: x86 "flags",
# AArch64 "Features"), in this order.
ISA_FLAGS = ("sse2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx_vnni",
             "avx512_bf16", "amx_int8", "asimd", "asimddp", "i8mm", "sve", "sve2")

# Extra x86 builds timed next to -march=native where this CPU can run them and the kernel path
# differs: what an AVX2-only host (Zen 1-3, Haswell..Comet Lake) and an AVX-VNNI one would run.
ALT_BUILDS = (
    ("AVX2 build", ("-std=c99", "-O3", "-mavx2", "-mfma", "-mno-avx512f", "-ffp-contract=off", "-fno-fast-math"),
     "avx2"),
    ("AVX-VNNI build", ("-std=c99", "-O3", "-mavx2", "-mfma", "-mavxvnni", "-mno-avx512f", "-ffp-contract=off",
                        "-fno-fast-math"), "avx_vnni"),
)


def isa_flags() -> list[str]:
    """This CPU's ISA extensions among ISA_FLAGS (empty where /proc/cpuinfo is not readable)."""
    have = host.cpu_features()
    return [f for f in ISA_FLAGS if f in have]


def _alt_builds(header: Path, header8: Path, native_f32: str, native_s8: str) -> list[tuple[str, Path, str]]:
    """(row name, bench executable, kernel path) of each ALT_BUILDS build this CPU runs whose path
    is not the native one."""
    if platform.machine() not in ("x86_64", "AMD64"):
        return []
    have = set(isa_flags())
    out = []
    for label, flags, need in ALT_BUILDS:
        if need not in have:
            continue
        for precision, hdr, native in (("float32", header, native_f32), ("int8", header8, native_s8)):
            try:
                path = host.kernel_path(hdr, flags)
            except TenetError:  # this compiler lacks the flag
                break
            if path != native and not any(path == p and precision in n for n, _, p in out):
                out.append((f"C {precision}, {label}", host.build(hdr, "bench", flags), path))
    return out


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


def hz(args: HzOptions) -> dict:
    limit_threads(1)
    import torch

    from tenet.codegen.emit_onnx import onnx_bytes, ort_session
    from tenet.codegen.instantiate import instantiate, load

    if args.calls < 1 or args.repeats < 1:
        raise TenetError("--calls and --repeats must be >= 1")
    baselines = _load_baselines(args.baseline)  # a bad file fails before the builds
    ckpt = load(args.checkpoint)
    policy = instantiate(ckpt, args.sentence, encoder=args.encoder, prog=PROG)
    spec = policy.spec
    rng = np.random.default_rng(0)
    obs_table = (policy.obs_mean + policy.obs_std * rng.normal(size=(64, spec.obs_dim))).astype(np.float32)

    q, calibration_note = _quantized(policy, obs_table)
    with tempfile.TemporaryDirectory() as tmp:
        header = Path(tmp) / "tenet_policy.h"
        header.write_text(render_header(policy, filename=header.name, command=f"{PROG} hz"), encoding="utf-8")
        bench_exe = host.build(header, "bench")
        cpol = host.load_header(header)
        header8 = Path(tmp) / "tenet_policy_int8.h"
        header8.write_text(render_header(q, filename=header8.name, command=f"{PROG} hz", precision="int8"),
                           encoding="utf-8")
        bench8_exe = host.build(header8, "bench")
        cpol8 = host.load_header(header8)
        path_f32, path_s8 = host.kernel_path(header), host.kernel_path(header8)
        alt = _alt_builds(header, header8, path_f32, path_s8)

    rows: dict[str, dict] = {}
    # short windows (~5 ms) and many of them: the median shrugs off the odd preemption
    c_calls = max(args.calls, 1000)
    c_rep = min(max(args.repeats * 30, 50), 1000)
    rows["C float32, C loop"] = dict(c_loop(bench_exe, c_calls, c_rep), path=path_f32)

    state = {"k": 0}
    obs_rows = [np.ascontiguousarray(o) for o in obs_table]
    rotate = itertools.cycle(obs_rows)  # the cheapest way to vary the input: what is timed is the call
    rows["C float32, cffi"] = median_us(lambda: cpol(next(rotate)), args.calls, args.repeats)
    rows["C int8, C loop"] = dict(c_loop(bench8_exe, c_calls, c_rep), path=path_s8)
    rows["C int8, cffi"] = median_us(lambda: cpol8(next(rotate)), args.calls, args.repeats)
    for name, exe, path in alt:
        rows[name] = dict(c_loop(exe, c_calls, c_rep), path=path)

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
    rows.update(baseline_rows(baselines, args.calls, args.repeats))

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
        "machine": {"cpu": _cpu_name(), "isa_flags": isa_flags(), "arch": platform.machine(),
                    "python": platform.python_version(), "torch": torch.__version__,
                    "compiler_flags": " ".join(host.HOST_FLAGS), "cores": os.cpu_count(),
                    "allowed_cores": allowed_cores()},
        "rows": rows,
        "two_cores": c_two_cores(bench_exe, c_calls, c_rep),
        "int8": _int8_summary(policy, q, cpol, cpol8, calibration_note, obs_table),
    }
    if args.sim_steps > 0:
        result["closed_loop"] = _closed_loop_all(policy, cpol, tp, args.sim_steps)
    return result


def _load_baselines(paths: list[str]) -> list:
    if not paths:
        return []
    from tenet.baselines.checkpoint import load_baseline

    return [load_baseline(p) for p in paths]


def _calls_for(fn: Callable[[], object], most: int, window_s: float = 0.25) -> int:
    """Calls per timed repeat for a slow backend: about `window_s` seconds' worth, 3..`most`."""
    for _ in range(3):
        fn()
    t0 = time.perf_counter()
    for _ in range(3):
        fn()
    per_call = (time.perf_counter() - t0) / 3
    return max(3, min(most, int(window_s / max(per_call, 1e-9))))


def baseline_rows(baselines: list, calls: int, repeats: int) -> dict[str, dict]:
    """One row per control step of each baseline (two for Prompt-DT-HN), PyTorch eager, batch 1,
    one thread (the caller's), observations drawn around the baseline's own normaliser."""
    if not baselines:
        return {}
    import torch

    from tenet.baselines.evaluate import ContextPolicy, hn_policy
    from tenet.policy import batched_forward

    rows: dict[str, dict] = {}
    labels: set[str] = set()
    for b in baselines:
        cfg = b.cfg
        rng = np.random.default_rng(0)
        obs_table = (b.norm.obs_mean + b.norm.obs_std * rng.normal(size=(64, cfg.obs_dim))).astype(np.float32)
        rotate = itertools.cycle(list(obs_table))
        prompt = None if b.prompts is None else b.prompts.select(np.array([0]))  # the first task's first prompt
        size = {"param_count": b.param_count, "weight_bytes": 4 * b.param_count, "method": b.method,
                "size": b.size, "checkpoint": str(b.path), "checkpoint_sha256": b.sha256}
        name = b.label if b.label not in labels else f"{b.label} [{b.path.name}]"
        labels.add(b.label)
        if b.method == "prompt-dt-hn":
            mlp = hn_policy(b, prompt).eval()
            obs_t = [torch.from_numpy(o[None].copy()) for o in obs_table]
            state = {"k": 0}

            def generated():
                state["k"] = (state["k"] + 1) & 63
                with torch.inference_mode():
                    return mlp(obs_t[state["k"]])

            rows[f"{name} MLP, PyTorch eager"] = dict(
                median_us(generated, calls, repeats), **size, policy_param_count=cfg.spec.param_count,
                per_step=f"the generated {cfg.spec.describe()} alone (weights generated once per episode)")
            prompt_t = prompt.tensors(b.norm)

            def everything():
                with torch.inference_mode():
                    theta = b.model(prompt_t)  # (1, P)
                    x = torch.from_numpy(b.norm.obs(next(rotate)))[None, None]  # (1, 1, obs_dim)
                    return batched_forward(cfg.spec, theta, x).clamp(-1.0, 1.0)

            n = _calls_for(everything, calls)
            rows[f"{name} full, PyTorch eager"] = dict(
                median_us(everything, n, repeats, warmup=3), **size,
                per_step=f"prompt encoder ({cfg.prompt_len} steps) + hypernetwork + MLP every step")
            continue
        policy = ContextPolicy(b, float(next(iter(b.config["target_return"].values()))), prompt)
        for _ in range(cfg.context):  # a full context: what every step after the first K costs
            policy(next(rotate))

        def step():
            policy.reward(0.0)
            return policy(next(rotate))

        n = _calls_for(step, calls)
        tokens = 3 * (cfg.context + cfg.prompt_len)
        rows[f"{name}, PyTorch eager"] = dict(
            median_us(step, n, repeats, warmup=3), **size,
            per_step=f"one forward over {tokens} tokens: K={cfg.context} steps"
                     + (f" + a {cfg.prompt_len}-step prompt" if cfg.prompt_len else ""))
    return rows


def _quantized(policy, fallback_obs: np.ndarray):
    """int8 policy for the Hz table: the export's own calibration, else the synthetic table."""
    from tenet.codegen.calibration import quantize_policy

    try:
        q = quantize_policy(policy, prog=PROG)
        return q, q.calibration
    except TenetError as exc:
        note = f"{len(fallback_obs)} synthetic observations ({exc})"
        return quantize.quantize(policy, fallback_obs, note), note


def _int8_summary(policy, q, cpol, cpol8, note: str, obs_table: np.ndarray) -> dict:
    """int8 vs float32 actions of the two compiled headers, on real states where available."""
    from tenet.codegen.calibration import calibration_observations

    try:
        real, where = calibration_observations(policy)
    except TenetError:
        real, where = obs_table, "the synthetic benchmark observations"
    d = np.abs(cpol8.batch(real) - cpol.batch(real))
    return {"calibration": note, "weight_bytes": q.weight_bytes, "compared_on": where,
            "max_abs_delta_action": float(d.max()), "mean_abs_delta_action": float(d.mean())}


def _closed_loop_all(policy, cpol, tp, steps: int) -> dict:
    suite = get_suite(policy.suite)
    task = policy.nearest.task if policy.nearest.task in suite.task_names else suite.task_names[0]
    env = suite.make_env(task, "test", 0)
    out = {"task": task}
    out["C float32 (cffi)"] = closed_loop(cpol, env, steps, policy.spec.act_dim)
    out["PyTorch eager"] = closed_loop(tp.act, env, steps, policy.spec.act_dim)
    return out


def _cpu_name() -> str:
    return host.cpuinfo_fields().get("model name") or platform.processor() or "unknown"


def format_table(result: dict) -> str:
    p = result["policy"]
    width = max([32, *(len(name) + 1 for name in result["rows"])])  # 32 unless a baseline's name is longer
    lines = [
        f"policy: {p['architecture']}, {p['param_count']:,} parameters, {p['weight_bytes']:,} weight bytes (float32)",
        f"sentence: {p['sentence']!r}  (nearest training task {printable(p['nearest_task'])})",
        f"machine: {result['machine']['cpu']}, batch 1, one core, median of repeats",
        f"ISA: {' '.join(result['machine'].get('isa_flags') or ['(unknown)'])}; "
        f"C built with {result['machine']['compiler_flags']} unless the row says otherwise",
        "",
        f"{'backend':<{width}}{'us/call':>10}{'Hz':>12}{'x eager':>9}  kernel path",
    ]
    for name, r in result["rows"].items():
        note = r.get("path", "") or (f"{r['param_count']:,} params, {r['weight_bytes']:,} B" if "param_count" in r
                                     else "")
        lines.append(f"{name:<{width}}{r['us_per_call']:>10.2f}{r['hz']:>12,.0f}{r['x_eager']:>9.1f}  {note}".rstrip())
    if any("param_count" in r for r in result["rows"].values()):
        lines.append("baselines: PyTorch eager, batch 1, one thread, one control step per call; parameters and "
                     "float32 weight bytes of the whole model")
        lines.extend(f"  {name}: {r['per_step']}" for name, r in result["rows"].items() if "per_step" in r)
    if "int8" in result:
        i8 = result["int8"]
        lines.append(f"int8: {i8['weight_bytes']:,} weight bytes; max |action int8 - float32| "
                     f"{i8['max_abs_delta_action']:.4f} (mean {i8['mean_abs_delta_action']:.5f}) on {i8['compared_on']}")
    two = result["two_cores"]
    note = two.get("note", "total of both cores")
    lines.append(f"{'C float32, 2 loops at once':<{width}}{'/'.join(f'{u:.2f}' for u in two['us_per_call_each']):>10}"
                 f"{two['hz_total']:>12,.0f}   ({note})")
    if "closed_loop" in result:
        cl = result["closed_loop"]
        lines.append("")
        lines.append(f"closed loop, MuJoCo Meta-World {printable(cl['task'])} (policy + env.step), steps/s:")
        for name in ("C float32 (cffi)", "PyTorch eager"):
            r = cl[name]
            lines.append(f"  {name:<26}{r['hz_policy_and_sim']:>10,.0f}   (sim alone {r['hz_sim_only']:,.0f})")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# tenet-bench mcu

def _mcu_headers(args: McuOptions, tmp: Path) -> list[tuple[str, Path]]:
    """(precision label, header path) pairs to measure."""
    if args.header is not None:
        header = Path(args.header)
        if not header.is_file():
            raise TenetError(f"no such header: {header}")
        if args.precision is not None:
            raise TenetError("--precision goes with --sentence (a header has its own precision)")
        prefix, bank = host.header_kind(header.read_text(encoding="utf-8"))
        if prefix != "tenet_policy" or bank:
            raise TenetError(f"the firmware examples run a plain header named tenet_policy (this one is "
                             f"{'a bank ' if bank else ''}'{prefix}'): export it without --name")
        return [("header", header.resolve())]
    limit_threads(1)
    from tenet.codegen.instantiate import instantiate, load

    sentence = args.sentence or DEFAULT_SENTENCE
    ckpt = load(args.checkpoint)
    policy = instantiate(ckpt, sentence, encoder=args.encoder, prog=PROG)
    calibration = load_calibration(args.calibration)
    out = []
    for precision in ([args.precision] if args.precision else ["f32", "int8"]):
        path = tmp / f"tenet_policy_{precision}.h"
        unit = quantize_all([policy], calibration, prog=PROG)[0] if precision == "int8" else policy
        path.write_text(render_header(unit, filename="tenet_policy.h", command=f"{PROG} mcu", precision=precision),
                        encoding="utf-8")
        out.append((precision, path))
    return out


def run_mcu(args: McuOptions) -> dict:
    fw_dir = mcu.firmware_dir(args.firmware_dir)
    targets = mcu.check_targets([t for t in (args.targets or ",".join(mcu.TARGETS)).split(",") if t])
    build_root = Path(args.build or mcu.default_build(fw_dir, "firmware-bench")).resolve()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, header in _mcu_headers(args, Path(tmp)):
            try:
                results = mcu.measure(fw_dir, str(header), targets, str(build_root / label))
            except mcu.FirmwareError as exc:
                raise TenetError(str(exc).splitlines()[0] if "missing" in str(exc) else str(exc)) from None
            for r in results:
                r["policy_header"] = str(header) if label == "header" else f"tenet-export ({label})"
                r["flash_text_rodata_bytes"] = r["text"] + r["rodata"]
                r["ram_with_stack_bytes"] = r["data"] + r["bss"] + r["stack_main_bytes"]
                rows.append(r)
    return {"unit_note": "instructions per inference counted by QEMU (-icount shift=0), not cycles",
            "targets": rows}


def format_mcu(result: dict) -> str:
    head = ("target", "precision", "bit-exact", "flash B (.text+.rodata)", "RAM B (.data+.bss+stack)",
            "no-libc image flash B", "policy B", "instructions/inference (QEMU), not cycles")
    rows = [head]
    for r in result["targets"]:
        rows.append((r["target"], str(r["precision"]), "yes" if r["ok"] else "NO",
                     f"{r['flash_text_rodata_bytes']:,}", f"{r['ram_with_stack_bytes']:,}",
                     f"{r['min_flash_bytes']:,}" if "min_flash_bytes" in r else "-",
                     f"{r['policy_bytes']:,}", f"{r['instructions_per_inference']:,}"))
    widths = [max(len(row[k]) for row in rows) for k in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("flash and RAM from the ELF section headers of the check image (newlib printf included); "
                 "stack from -fcallgraph-info=su;")
    lines.append("no-libc image = startup + policy + recorded data, no stdio (Cortex-M). "
                 "Instructions are QEMU instruction counts, not cycles.")
    return "\n".join(lines)


def _write_json(out: Path, result: dict) -> None:
    write_atomic(out, (json.dumps(result, indent=2, sort_keys=False) + "\n").encode(), "--json")
    print(f"wrote {printable(str(out))}")


def _main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    namespace = parser.parse_args(argv)
    if namespace.command is None:  # the usage with every command and what it measures, then the error
        sys.stderr.write(parser.format_help())
        raise TenetError(f"give a command: {' or '.join(COMMANDS)} (e.g. {PROG} hz)")
    cls = COMMANDS[namespace.command][0]
    args = options.from_namespace(cls, namespace)
    json_out = check_output_path(args.json, "--json") if args.json else None  # before minutes of work
    if isinstance(args, McuOptions):
        result = run_mcu(args)
        print(format_mcu(result))
        code = 0 if all(r["ok"] for r in result["targets"]) else 1
    else:
        result = hz(args)
        print(format_table(result))
        code = 0
    if json_out is not None:
        _write_json(json_out, result)
    return code


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
