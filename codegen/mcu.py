"""Build, run and measure the firmware examples: the engine behind `tenet-bench mcu`,
firmware_examples/run_all.sh and tests/test_firmware.py.

    python -m tenet.codegen.mcu --firmware-dir firmware_examples [--header PATH] [--targets a,b]

The board sources (CMake project, startup code, linker scripts, toolchain files) live in a source
checkout's firmware_examples/; every function here takes that folder as `fw_dir`, and nothing
looks for it beside the installed package. Per target: CMake configure (against generated headers
written once by tenet.codegen.mcu_data) + build (-j1), the bit-exact check image under QEMU
(timeout, magic line, exit code), the benchmark image under QEMU with `-icount shift=0`, sizes from
the ELF section headers, stack from the -fcallgraph-info=su files. The standard library and
tenet's CLI helpers only: no torch, no simulator.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import re
import shutil
import struct
import subprocess
import time

from tenet.cli import options, run_main
from tenet.cli.options import option
from tenet.codegen.mcu_data import FirmwareError, default_observations, golden_header, prepare

TARGETS = ("cortex-m4f-an386", "cortex-m33-an505", "cortex-m3-lm3s6965", "riscv32-virt")
MAGIC = "~~~TENET FIRMWARE OK~~~"
QEMU_TIMEOUT_S = 60

_ARM = [("program", "arm-none-eabi-gcc", "gcc-arm-none-eabi"),
        ("arm-lib", "librdimon.a", "libnewlib-arm-none-eabi"),
        ("program", "qemu-system-arm", "qemu-system-arm")]
_RISCV = [("program", "riscv64-unknown-elf-gcc", "gcc-riscv64-unknown-elf"),
          ("path", "/usr/lib/picolibc/riscv64-unknown-elf/lib/rv32imac/ilp32/libc.a",
           "picolibc-riscv64-unknown-elf"),
          ("program", "qemu-system-riscv32", "qemu-system-misc")]
REQUIREMENTS = {"cortex-m4f-an386": _ARM, "cortex-m33-an505": _ARM, "cortex-m3-lm3s6965": _ARM,
                "riscv32-virt": _RISCV}
COMMON_REQUIREMENTS = [("program", "cmake", "cmake"), ("program", "make", "make"),
                       ("program", "cc", "gcc")]


def firmware_dir(path: str | None = None) -> str:
    """The firmware_examples/ folder to build (`path`, else ./firmware_examples), absolute; a
    one-line error where there is none (an installed package carries no board sources)."""
    candidate = path if path is not None else "firmware_examples"
    if not os.path.isfile(os.path.join(candidate, "CMakeLists.txt")):
        where = f"'{path}'" if path is not None else "./firmware_examples"
        raise FirmwareError(f"no firmware examples at {where}: this needs the firmware_examples/ folder of a "
                            "source checkout (pass --firmware-dir DIR)")
    return os.path.abspath(candidate)


def default_build(fw_dir: str, name: str = "firmware") -> str:
    """build/<name> beside the firmware folder (the checkout's build/ directory)."""
    return os.path.join(os.path.dirname(os.path.abspath(fw_dir)), "build", name)


# --------------------------------------------------------------------------------------------
# Toolchain checks

def missing_requirements(targets: tuple[str, ...] | list[str]) -> list[tuple[str, str]]:
    """(what is missing, Debian package to install) for the given targets; empty if all there."""
    wanted = list(COMMON_REQUIREMENTS)
    for target in targets:
        wanted += [item for item in REQUIREMENTS[target] if item not in wanted]
    missing = []
    for kind, name, package in wanted:
        if kind == "program":
            present = shutil.which(name) is not None
        elif kind == "arm-lib":
            present = shutil.which("arm-none-eabi-gcc") is not None and os.path.isabs(subprocess.run(
                ["arm-none-eabi-gcc", f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip())
        else:
            present = os.path.exists(name)
        if not present:
            missing.append((name, package))
    return missing


def missing_message(missing: list[tuple[str, str]]) -> str:
    """The exact install command for what is missing."""
    packages = sorted({package for _, package in missing})
    names = ", ".join(name for name, _ in missing)
    return f"missing {names}: install with `apt-get install -y {' '.join(packages)}`"


# --------------------------------------------------------------------------------------------
# Build and run

@dataclasses.dataclass
class Build:
    """One configured and built target (paths from the build tree's tenet_fw_target.json)."""
    target: str
    build_dir: str
    qemu: list[str]
    fw_elf: str
    bench_elf: str
    bench_runs: int
    nm: str
    min_elf: str = ""  # the no-libc check image (Cortex-M only), "" where the target has none
    kernel_elfs: dict[str, str] = dataclasses.field(default_factory=dict)  # "s8"/"f32" -> kernel test image


def build(fw_dir: str, target: str, build_dir: str, gen_dir: str, bench_runs: int = 16,
          kernel_tests: bool = False) -> Build:
    """cmake configure + build (-j1) of one target of `fw_dir` against ready generated headers;
    kernel_tests: also runtime_c's kernel unit tests as images (Build.kernel_elfs)."""
    toolchain = os.path.join(fw_dir, target, "toolchain.cmake")
    configure = ["cmake", "-S", fw_dir, "-B", build_dir, f"-DCMAKE_TOOLCHAIN_FILE={toolchain}",
                 f"-DTENET_DATA_DIR={os.path.abspath(gen_dir)}", f"-DTENET_FW_BENCH_RUNS={bench_runs}",
                 f"-DTENET_FW_KERNEL_TESTS={'ON' if kernel_tests else 'OFF'}", "-DCMAKE_BUILD_TYPE="]
    for cmd in (configure, ["cmake", "--build", build_dir, "-j1"]):
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-15:])
            raise FirmwareError(f"{target}: `{' '.join(cmd)}` failed:\n{tail}")
    with open(os.path.join(build_dir, "tenet_fw_target.json")) as handle:
        info = json.load(handle)
    nm = _cache_value(build_dir, "CMAKE_NM") or "nm"
    return Build(target, build_dir, info["qemu"], info["fw_elf"], info["bench_elf"], info["bench_runs"], nm,
                 info.get("min_elf", ""), info.get("kernel_elfs", {}))


def _cache_value(build_dir: str, key: str) -> str | None:
    with open(os.path.join(build_dir, "CMakeCache.txt")) as handle:
        for line in handle:
            if line.startswith(key + ":"):
                return line.split("=", 1)[1].strip()
    return None


@dataclasses.dataclass
class Run:
    """One QEMU run: exit code (None on timeout), merged output, wall time."""
    returncode: int | None
    output: str
    seconds: float


def run_qemu(qemu: list[str], elf: str, icount: bool = False, timeout: float = QEMU_TIMEOUT_S) -> Run:
    """Run an image under QEMU; semihosting output may arrive on stdout or stderr, so merge them."""
    cmd = list(qemu[:-1]) + (["-icount", "shift=0"] if icount else []) + [qemu[-1], elf]
    start = time.perf_counter()
    try:
        done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace",
                              timeout=timeout, stdin=subprocess.DEVNULL)  # a program may print any bytes
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        return Run(None, out + f"\n(timed out after {timeout:.0f} s)", time.perf_counter() - start)
    return Run(done.returncode, done.stdout, time.perf_counter() - start)


def check_passed(run: Run) -> bool:
    """Success means exit code 0 AND the magic line (either alone could be an accident)."""
    return run.returncode == 0 and MAGIC in run.output


# --------------------------------------------------------------------------------------------
# Measurements

def elf_sections(path: str) -> list[tuple[str, int, int, int]]:
    """(name, type, flags, size) of every section of a 32-bit little-endian ELF file."""
    with open(path, "rb") as handle:
        data = handle.read()
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise FirmwareError(f"{path}: not a 32-bit little-endian ELF file")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
    headers = [struct.unpack_from("<IIIIIIIIII", data, shoff + k * shentsize) for k in range(shnum)]
    strtab_off = headers[shstrndx][4]

    def name(offset: int) -> str:
        end = data.index(b"\0", strtab_off + offset)
        return data[strtab_off + offset:end].decode()

    return [(name(h[0]), h[1], h[2], h[5]) for h in headers]


SHF_WRITE, SHF_ALLOC, SHF_EXECINSTR = 0x1, 0x2, 0x4
SHT_NOBITS = 8


def elf_sizes(path: str) -> dict[str, int]:
    """Flash and RAM from the section headers.

    text = executable sections (vectors, code), rodata = other read-only allocated sections
    (weights live here), data = initialised writable (in RAM, its image also in flash),
    bss = zero-initialised. flash_bytes = text + rodata + data (what is programmed),
    ram_bytes = data + bss (static RAM, without stack)."""
    sizes = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for _, kind, flags, size in elf_sections(path):
        if not flags & SHF_ALLOC:
            continue
        if kind == SHT_NOBITS:
            sizes["bss"] += size
        elif flags & SHF_WRITE:
            sizes["data"] += size
        elif flags & SHF_EXECINSTR:
            sizes["text"] += size
        else:
            sizes["rodata"] += size
    sizes["flash_bytes"] = sizes["text"] + sizes["rodata"] + sizes["data"]
    sizes["ram_bytes"] = sizes["data"] + sizes["bss"]
    return sizes


def policy_bytes(nm: str, elf: str, prefix: str = "tenet_policy") -> int:
    """Bytes of the policy's own symbols (weights, normaliser, out-of-line kernels) in the image."""
    done = subprocess.run([nm, "-S", elf], capture_output=True, text=True, check=True)
    total = 0
    for line in done.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3].startswith(prefix):
            total += int(parts[1], 16)
    return total


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?\\n(\d+) bytes \((static|dynamic[^)]*)\)')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def stack_usage(build_dir: str, exe: str, root: str) -> dict[str, object]:
    """Worst-case stack of `root` over our own code, from gcc -fcallgraph-info=su (.ci files).

    Library functions (printf, soft-float helpers) have no .ci entry and count as 0; they are
    listed so the number is not mistaken for the whole story."""
    frames: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    dynamic = False
    for path in glob.glob(os.path.join(build_dir, "CMakeFiles", f"{exe}.dir", "**", "*.ci"), recursive=True):
        with open(path) as handle:
            text = handle.read()
        for title, size, kind in _NODE.findall(text):
            frames[title] = int(size)
            dynamic = dynamic or kind != "static"
        for source, target in _EDGE.findall(text):
            edges.setdefault(source, set()).add(target)
    external: set[str] = set()

    def worst(node: str, seen: frozenset[str]) -> int:
        if node in seen:
            raise FirmwareError(f"recursion through {node}: stack use is unbounded")
        if node not in frames:
            external.add(node.rsplit(":", 1)[-1])
            return 0
        below = [worst(child, seen | {node}) for child in edges.get(node, ())]
        return frames[node] + max(below, default=0)

    if root not in frames:
        raise FirmwareError(f"{build_dir}: no -fcallgraph-info entry for {root}")
    return {"bytes": worst(root, frozenset()), "dynamic": dynamic, "not_counted": sorted(external)}


_BENCH = re.compile(r"TENET_BENCH counter=(\S+) empty=(\d+) spin_loops=(\d+) spin1=(\d+) spin2=(\d+) "
                    r"runs=(\d+) policy=(\d+)")


def parse_bench(output: str) -> dict[str, object]:
    """Instructions per inference from bench.c's line.

    The spin loop runs 2 instructions per iteration; spin2 - spin1 counters units cover exactly
    2 * spin_loops extra instructions, which calibrates units -> instructions (40 per SysTick
    tick on mps2-an386, 1 per minstret unit on RISC-V)."""
    found = _BENCH.search(output)
    if found is None:
        raise FirmwareError(f"no TENET_BENCH line in the benchmark output:\n{output.strip()[-500:]}")
    counter = found.group(1)
    empty, loops, spin1, spin2, runs, policy = (int(v) for v in found.groups()[1:])
    if spin2 <= spin1:
        raise FirmwareError(f"the {counter} counter does not advance with instructions (is -icount on?)")
    measured = 2 * loops / (spin2 - spin1)
    # Each reading is quantised to one unit, so the ratio is known to +-measured/(spin2-spin1);
    # a whole number inside that band (a timer on the CPU clock divided by an integer) is taken.
    nearest = round(measured)
    per_unit = float(nearest) if abs(measured - nearest) <= 1.01 * measured / (spin2 - spin1) else measured
    return {"counter": counter, "instructions_per_unit": round(per_unit, 3),
            "instructions_per_unit_measured": round(measured, 4), "runs": runs,
            "instructions_per_inference": round((policy - empty) * per_unit / runs)}


# --------------------------------------------------------------------------------------------
# The whole job

def measure_target(fw_dir: str, target: str, build_root: str, gen_dir: str,
                   bench: bool = True) -> dict[str, object]:
    """Build one target, run the check (and the benchmark), and gather every number."""
    result: dict[str, object] = {"target": target, "ok": False}
    built = build(fw_dir, target, os.path.join(build_root, target), gen_dir)
    check = run_qemu(built.qemu, built.fw_elf)
    result.update(qemu_machine=built.qemu[built.qemu.index("-M") + 1], fw_elf=built.fw_elf,
                  returncode=check.returncode, magic_line=MAGIC in check.output,
                  qemu_seconds=round(check.seconds, 3), output=check.output)
    result.update(elf_sizes(built.fw_elf))
    result["policy_bytes"] = policy_bytes(built.nm, built.fw_elf)
    inference = stack_usage(built.build_dir, "tenet_fw", "tenet_fw_infer")
    whole = stack_usage(built.build_dir, "tenet_fw", "main")
    result.update(stack_inference_bytes=inference["bytes"], stack_main_bytes=whole["bytes"],
                  stack_not_counted=whole["not_counted"])
    result["ram_total_bytes"] = result["ram_bytes"] + whole["bytes"]  # type: ignore[operator]
    result["ok"] = check_passed(check)
    if built.min_elf:
        # no stdio, no libc: exit status = number of mismatching action entries
        small = run_qemu(built.qemu, built.min_elf)
        sizes = elf_sizes(built.min_elf)
        result.update(min_returncode=small.returncode, min_ok=small.returncode == 0,
                      min_flash_bytes=sizes["flash_bytes"], min_text_rodata_bytes=sizes["text"] + sizes["rodata"],
                      min_ram_bytes=sizes["ram_bytes"])
        result["ok"] = result["ok"] and small.returncode == 0
    if bench:
        timed = run_qemu(built.qemu, built.bench_elf, icount=True)
        result["bench_qemu_seconds"] = round(timed.seconds, 3)
        if timed.returncode != 0:
            raise FirmwareError(f"{target}: benchmark image failed ({timed.returncode}):\n{timed.output[-500:]}")
        result.update(parse_bench(timed.output))
    return result


def summary_table(results: list[dict[str, object]]) -> str:
    """Fixed-width table for the console."""
    head = ("target", "result", "flash B", "RAM B", "stack B", "policy B", "no-libc flash B", "instr/inf (QEMU)",
            "QEMU s")
    rows = [head]
    for r in results:
        rows.append((str(r["target"]), "OK" if r.get("ok") else str(r.get("error", "MISMATCH")),
                     str(r.get("flash_bytes", "-")), str(r.get("ram_bytes", "-")),
                     str(r.get("stack_main_bytes", "-")), str(r.get("policy_bytes", "-")),
                     str(r.get("min_flash_bytes", "-")),
                     f"{r['instructions_per_inference']:,}" if "instructions_per_inference" in r else "-",
                     str(r.get("qemu_seconds", "-"))))
    widths = [max(len(row[k]) for row in rows) for k in range(len(head))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    notes = ("flash = .text+.rodata+.data image; RAM = .data+.bss; stack = worst path from main over "
             "own code (-fcallgraph-info=su, libc excluded);\nno-libc flash = the same check without stdio/newlib "
             "(tenet_min.elf, Cortex-M);\ninstr/inf = instructions per inference "
             "counted by QEMU -icount shift=0, not cycles.")
    return "\n".join(lines) + "\n" + notes


def header_precision(path: str) -> str:
    """'float32' or 'int8' from the header comment (tenet-export writes `Precision: ...`)."""
    with open(path) as handle:
        head = handle.read(8000)
    found = re.search(r"Precision:?\s+(float32|f32|int8)", head)
    return {"f32": "float32"}.get(found.group(1), found.group(1)) if found else "unknown"


def check_targets(targets: list[str]) -> list[str]:
    """Known target names, or a one-line error (cheap: callers check before exporting)."""
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:
        raise FirmwareError(f"unknown target {', '.join(unknown)} (choose from {', '.join(TARGETS)})")
    return targets


def _check_toolchains(targets: list[str]) -> None:
    check_targets(targets)
    missing = missing_requirements(targets)
    if missing:
        raise FirmwareError(missing_message(missing))


def measure(fw_dir: str, header: str | None, targets: list[str] | None = None, build_root: str | None = None,
            obs: str | None = None) -> list[dict]:
    """Build and run `header` (default: the golden one) on each target; one dict per target:
    flash (.text + .rodata + .data image), RAM (.data + .bss) and worst-case stack of our own code,
    bytes of the policy's own symbols, instructions per inference counted by QEMU (not cycles),
    and whether the image reproduced the host build's actions bit for bit."""
    chosen = list(targets or TARGETS)
    _check_toolchains(chosen)
    build_root = build_root or default_build(fw_dir)
    gen_dir = os.path.join(build_root, "gen")
    info = prepare(fw_dir, header, obs or default_observations(fw_dir), gen_dir)
    precision = header_precision(os.path.join(gen_dir, "tenet_policy.h"))
    results = []
    for target in chosen:
        result = measure_target(fw_dir, target, build_root, gen_dir, bench=True)
        result.pop("output")
        result["policy_header"] = info["policy"]
        result["precision"] = precision
        results.append(result)
    return results


def run_all(fw_dir: str, header: str | None, targets: list[str], build_root: str, obs: str,
            bench: bool = True, verbose: bool = True) -> tuple[int, list[dict[str, object]]]:
    """Everything run_all.sh promises; returns (exit code, per-target results)."""
    _check_toolchains(targets)
    header = header or golden_header(fw_dir)
    print(f"policy header: {header}", flush=True)
    gen_dir = os.path.join(build_root, "gen")
    info = prepare(fw_dir, header, obs, gen_dir)
    print(f"host reference: {info['steps']} steps of {os.path.basename(obs)} -> {gen_dir}/tenet_expected.h", flush=True)
    results = []
    for target in targets:
        try:
            result = measure_target(fw_dir, target, build_root, gen_dir, bench=bench)
        except FirmwareError as exc:
            result = {"target": target, "ok": False, "error": "BUILD/RUN FAILED", "message": str(exc)}
            print(f"{target}: {exc}", flush=True)
        else:
            if verbose or not result["ok"]:
                print(f"--- {target} ({result['qemu_machine']}): exit {result['returncode']}, "
                      f"{result['qemu_seconds']} s", flush=True)
                print("\n".join(str(result["output"]).strip().splitlines()[-3 if result["ok"] else -40:]))
        results.append(result)
    print(summary_table(results), flush=True)
    return (0 if all(r["ok"] for r in results) else 1), results


def write_json(path: str, results: list[dict[str, object]]) -> None:
    """Atomic JSON write of the results (without the full QEMU output)."""
    slim = [{k: v for k, v in r.items() if k != "output"} for r in results]
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as handle:
        json.dump({"unit_note": "instructions counted by QEMU (-icount shift=0), not cycles",
                   "targets": slim}, handle, indent=1)
        handle.write("\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# run_all.sh

PROG = "run_all.sh"


@dataclasses.dataclass
class RunAllOptions:
    """firmware_examples/run_all.sh's command line."""

    firmware_dir: str = option("firmware_examples", "the firmware_examples/ folder of a source checkout")
    header: str | None = option(None, "policy header to run (default: the golden data/tenet_policy.h)")
    targets: str = option(",".join(TARGETS), "comma-separated target folders")
    build: str | None = option(None, "build directory (default: build/firmware beside the firmware folder)")
    obs: str | None = option(None, "recorded observations (JSON; default: data/reach-v3.json)")
    no_bench: bool = option(False, "skip the instruction count", action="store_true")
    json: str | None = option(None, "also write the per-target results here")


def _main(argv: list[str] | None = None) -> int:
    args = options.parse(RunAllOptions, argv, PROG, "Build every firmware example, run it under QEMU and "
                                                    "check it against the host build bit for bit.")
    fw_dir = firmware_dir(args.firmware_dir)
    targets = [t for t in args.targets.split(",") if t]
    if args.header is not None and not os.path.isfile(args.header):
        raise FirmwareError(f"no such header: {args.header}")
    code, results = run_all(fw_dir, os.path.abspath(args.header) if args.header else None, targets,
                            os.path.abspath(args.build or default_build(fw_dir)),
                            os.path.abspath(args.obs or default_observations(fw_dir)), bench=not args.no_bench)
    if args.json:
        write_json(args.json, results)
    return code


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
