"""`tenet-export SENTENCE [SENTENCE...] -o OUT`: a sentence -> a C header (or ONNX model) of its
policy; several sentences (each one quoted argument) -> one policy-bank header.

Heavy modules (torch, transformers: `instantiate`, `emit_onnx`) are imported only after the
arguments and the output path have been checked, so a mistake is reported at once; the dataset
modules (`calibration`) only where int8 calibration needs the instructed task's expert states.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tenet.cli import limit_threads, options, run_main, warn
from tenet.cli.options import option
from tenet.codegen.emit_c import bank_weight_bytes, check_name, render_bank, render_header
from tenet.codegen.quantize import QuantizedPolicy, quantize_supplied
from tenet.codegen.sentence import EXTRAPOLATION_COSINE, normalise_sentence
from tenet.errors import TenetError

PROG = "tenet-export"
FORMATS = ("c", "onnx")
_SUFFIX_FORMAT = {".h": "c", ".hpp": "c", ".onnx": "onnx"}


@dataclass
class ExportOptions:
    """tenet-export's command line."""

    sentence: list[str] = option(
        help="the task in words, one quoted argument per sentence; several sentences give a policy bank",
        positional=True, nargs="+")
    output: str = option(help="output file (.h for C, .onnx for ONNX)", flags=("-o", "--output"), required=True)
    checkpoint: str = option("mt50", "shipped checkpoint name or a path (default: mt50)")
    encoder: str | None = option(
        None, "local directory of the checkpoint's text encoder, if it lives elsewhere than recorded")
    precision: str = option("f32", "weight precision (default f32)", choices=("f32", "int8"))
    calibration: str | None = option(
        None, "int8: observations (n, obs_dim) to calibrate the activation scales on, instead of the instructed "
              "task's expert states from the local dataset", metavar="OBS.npy")
    name: str = option("tenet_policy", "C prefix: NAME_act(), NAME_OBS_DIM, ... (default tenet_policy)")
    format: str | None = option(None, "output format (default: from the -o suffix)", choices=FORMATS)
    quiet: bool = option(False, "print only warnings and errors", flags=("-q", "--quiet"), action="store_true")


def build_parser() -> argparse.ArgumentParser:
    return options.build_parser(
        ExportOptions, PROG,
        "Turn a task sentence into a dependency-free C99 header (or ONNX model) of its policy.",
        epilog='examples: tenet-export "pick the puck and place it" -o policy.h\n'
               '          tenet-export "open the drawer" "close the drawer" -o bank.h   (a policy bank)',
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def resolve_format(output: Path, fmt: str | None) -> str:
    if fmt:
        return fmt
    try:
        return _SUFFIX_FORMAT[output.suffix.lower()]
    except KeyError:
        raise TenetError(f"cannot tell the format from '{output.name}': use a .h or .onnx suffix or --format") from None


def check_output(output: Path) -> Path:
    """The output's directory must exist and be writable; a directory itself is not a file name."""
    parent = output.parent if str(output.parent) else Path(".")
    if output.is_dir():
        raise TenetError(f"output '{output}' is a directory")
    if not parent.is_dir():
        raise TenetError(f"output directory '{parent}' does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise TenetError(f"output directory '{parent}' is not writable")
    try:  # probe now (root passes os.access everywhere), not after seconds of work
        fd, probe = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise TenetError(f"output directory '{parent}' is not writable ({exc.strerror})") from None
    return output


def write_atomic(path: Path, data: bytes) -> None:
    """Write beside the target and rename over it: readers see the old file or the new, never half."""
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise TenetError(f"cannot write to '{parent}': {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        mode = 0o644
        if path.exists():
            mode = path.stat().st_mode & 0o777
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except OSError as exc:
        raise TenetError(f"cannot write '{path}': {exc.strerror}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def parse_sentences(args: list[str]) -> list[str]:
    """Each positional argument is one sentence. Several one-word arguments are almost surely an
    unquoted sentence; a bank may not repeat a sentence."""
    sentences = [normalise_sentence(a) for a in args]
    if len(sentences) > 1 and all(len(s.split()) == 1 for s in sentences):
        raise TenetError(f'several one-word sentences: did you forget the quotes? (e.g. "{" ".join(sentences)}")')
    seen: set[str] = set()
    for s in sentences:
        if s in seen:
            raise TenetError(f'duplicate sentence in the bank: "{s}" (give each sentence once)')
        seen.add(s)
    return sentences


def load_calibration(path: str | None) -> np.ndarray | None:
    """--calibration FILE.npy -> float32 (n, obs_dim) array (shape checked against the policy later)."""
    if path is None:
        return None
    try:
        obs = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise TenetError(f"cannot read calibration observations '{path}': {exc}") from None
    if obs.ndim != 2 or obs.shape[0] == 0 or not np.issubdtype(obs.dtype, np.number):
        raise TenetError(f"calibration observations '{path}' must be a numeric (n, obs_dim) array, got {obs.shape}")
    return obs.astype(np.float32)


def quantize_all(policies: list, calibration: np.ndarray | None) -> list[QuantizedPolicy]:
    """int8: each policy quantised on the given observations, else on its instructed task's
    expert states (only then are the dataset and simulator modules imported)."""
    if calibration is not None:
        return [quantize_supplied(p, calibration) for p in policies]
    from tenet.codegen.calibration import quantize_policy

    return [quantize_policy(p) for p in policies]


def export(argv: list[str] | None = None) -> int:
    args = options.from_namespace(ExportOptions, build_parser().parse_args(argv))
    sentences = parse_sentences(args.sentence)
    bank = len(sentences) > 1
    name = check_name(args.name)
    output = check_output(Path(args.output))
    fmt = resolve_format(output, args.format)
    if fmt == "onnx" and args.precision != "f32":
        raise TenetError("ONNX export is float32 only (drop --precision int8)")
    if fmt == "onnx" and bank:
        raise TenetError("ONNX export takes one sentence (policy banks are C headers: use a .h output)")
    if args.calibration is not None and args.precision != "int8":
        raise TenetError("--calibration is for --precision int8 only")
    calibration = load_calibration(args.calibration)
    command = shlex.join([PROG, *(argv if argv is not None else sys.argv[1:])])

    limit_threads(1)
    from tenet.codegen import instantiate as inst
    from tenet.codegen.emit_onnx import onnx_bytes

    ckpt = inst.load(args.checkpoint)
    policies = [inst.instantiate(ckpt, s, encoder=args.encoder, prog=PROG) for s in sentences]
    notes: list[str] = []
    if fmt == "c":
        units = policies
        if args.precision == "int8":
            units = quantize_all(policies, calibration)
            notes = [q.calibration for q in units]
        if bank:
            text = render_bank(units, name=name, filename=output.name, command=command,
                                      precision=args.precision)
        else:
            text = render_header(units[0], name=name, filename=output.name, command=command,
                                        precision=args.precision)
        data = text.encode("utf-8")
        nbytes = bank_weight_bytes(policies, args.precision)
    else:
        data = onnx_bytes(policies[0], command=command)
        nbytes = 4 * policies[0].param_count
    write_atomic(output, data)

    first = policies[0]
    if not args.quiet:
        kind = f"bank of {len(policies)} policies, " if bank else ""
        print(f"{PROG}: wrote {output} ({fmt}, {kind}{args.precision}, {len(data):,} bytes)")
        print(f"  policy      {first.spec.describe()}, {first.param_count:,} parameters"
              f"{' each' if bank else ''}, {nbytes:,} weight bytes")
        print(f"  checkpoint  {first.checkpoint_path.name} ({first.suite}, sha256 {first.checkpoint_sha256[:12]}...)")
        for k, policy in enumerate(policies):
            n = policy.nearest
            label = f"  task {k:<6}" if bank else "  nearest   "
            lead = f'"{policy.sentence}" -> ' if bank else ""
            print(f"{label} {lead}[{n.task}] \"{n.text}\" (cosine {n.cosine:.3f})")
            if notes:
                print(f"  {'':<10} calibrated on {notes[k]}")
    for policy in policies:
        n = policy.nearest
        if n.cosine < EXTRAPOLATION_COSINE:
            about = f' "{policy.sentence}"' if bank else ""
            warn(PROG, f"the sentence{about} is unlike every training description (best cosine {n.cosine:.2f} < "
                       f"{EXTRAPOLATION_COSINE}): the policy is an extrapolation")
    return 0


def export_main(argv: list[str] | None = None) -> None:
    run_main(export, PROG, argv)


if __name__ == "__main__":
    export_main()
