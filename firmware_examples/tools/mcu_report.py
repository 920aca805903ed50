"""Per-target size and instruction count of one policy header, as JSON: groundwork for
`tenet-bench mcu`, which can run this script or import `measure` from it.

    python3 firmware_examples/tools/mcu_report.py --header policy.h --json mcu.json \
        [--targets cortex-m4f-an386,riscv32-virt] [--build build/firmware]

Per target: flash (.text + .rodata + .data image), RAM (.data + .bss) and worst-case stack of
our own code (gcc -fcallgraph-info=su), all read from the real ELF / build; bytes of the policy's
own symbols; instructions per inference counted by QEMU (-icount shift=0; SysTick on Cortex-M,
minstret on RISC-V, calibrated with a loop of known length) -- instructions, not cycles; and
whether the image reproduced the host build's actions bit for bit.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import tenet_fw  # noqa: E402  (sibling module)


def header_precision(path: str) -> str:
    """'float32' or 'int8' from the header comment (tenet-export writes `Precision: ...`)."""
    with open(path) as handle:
        head = handle.read(8000)
    found = re.search(r"Precision:?\s+(float32|f32|int8)", head)
    return {"f32": "float32"}.get(found.group(1), found.group(1)) if found else "unknown"


def measure(header: str | None, targets: list[str] | None = None,
            build_root: str = tenet_fw.DEFAULT_BUILD, obs: str = tenet_fw.DEFAULT_OBS) -> list[dict]:
    """Build and run `header` on each target; one dict per target (see module doc).

    Raises tenet_fw.FirmwareError for a missing toolchain or unusable header."""
    chosen = list(targets or tenet_fw.TARGETS)
    missing = tenet_fw.missing_requirements(chosen)
    if missing:
        raise tenet_fw.FirmwareError(tenet_fw.missing_message(missing))
    gen_dir = os.path.join(build_root, "gen")
    tenet_fw.prepare(header, obs, gen_dir)
    precision = header_precision(os.path.join(gen_dir, "tenet_policy.h"))
    results = []
    for target in chosen:
        result = tenet_fw.measure_target(target, build_root, gen_dir, bench=True)
        result.pop("output")
        result["policy_header"] = header or "sample"
        result["precision"] = precision
        results.append(result)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--header", help="policy header (default: the sample header)")
    parser.add_argument("--json", required=True, help="output file")
    parser.add_argument("--targets", default=",".join(tenet_fw.TARGETS))
    parser.add_argument("--build", default=tenet_fw.DEFAULT_BUILD)
    parser.add_argument("--obs", default=tenet_fw.DEFAULT_OBS)
    args = parser.parse_args(argv)
    try:
        targets = [t for t in args.targets.split(",") if t]
        unknown = [t for t in targets if t not in tenet_fw.TARGETS]
        if unknown:
            raise tenet_fw.FirmwareError(f"unknown target {', '.join(unknown)}")
        results = measure(os.path.abspath(args.header) if args.header else None, targets,
                          os.path.abspath(args.build), os.path.abspath(args.obs))
    except tenet_fw.FirmwareError as exc:
        print(f"mcu_report.py: error: {exc}", file=sys.stderr)
        return 2
    tenet_fw.write_json(args.json, results)
    print(tenet_fw.summary_table(results))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
