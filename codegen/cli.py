"""`tenet-export SENTENCE [SENTENCE...] -o OUT`: a sentence -> a C header (or ONNX model) of its
policy; several sentences (each one quoted argument) -> one policy-bank header.

Heavy modules (torch, transformers: `instantiate`, `emit_onnx`) are imported only after the
arguments and the output path have been checked, so a mistake is reported at once; the dataset
modules (`calibration`) only where int8 calibration needs the instructed task's expert states.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from tenet.cli import limit_threads, options, printable, run_main, undecodable, warn
from tenet.cli.options import option
from tenet.codegen.emit_c import MCU_LAYOUTS, bank_weight_bytes, check_mcu_layout, check_name, render_bank, render_header
from tenet.codegen.quantize import QuantizedPolicy, quantize_supplied
from tenet.codegen.sentence import EXTRAPOLATION_COSINE, check_distinct, normalise_sentence
from tenet.errors import TenetError
from tenet.paths import check_output_path, write_atomic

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
    mcu_layout: str = option(
        "size", "int8 weight layout: size (int8 weights, every target's fast paths) or speed (pre-widened to "
                "int16 for the Cortex-M DSP loop: one more flash byte per weight, ~30% fewer instructions on "
                "Cortex-M4/M7/M33; other targets then take a portable loop) (default size)", choices=MCU_LAYOUTS)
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


def shown_bytes(text: str) -> str:
    """`text` for a message: undecodable bytes as \\xNN, as the user typed them."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def check_text_arguments(args: ExportOptions) -> None:
    """Every argument must be UTF-8 text: the sentence goes to the encoder and into the header, a
    path into the header's comments. Checked before anything is loaded."""
    for k, sentence in enumerate(args.sentence):
        if undecodable(sentence):
            which = "the sentence" if len(args.sentence) == 1 else f"sentence {k + 1}"
            raise TenetError(f"{which} is not valid UTF-8 text: '{shown_bytes(sentence)}' (give it as UTF-8)")
    for f in fields(ExportOptions):
        value = getattr(args, f.name)
        if isinstance(value, str) and undecodable(value):
            flag = "-o" if f.name == "output" else f"--{f.name}"
            raise TenetError(f"{flag} '{shown_bytes(value)}' is not valid UTF-8 (use a UTF-8 name)")


def parse_sentences(args: list[str]) -> list[str]:
    """Each positional argument is one sentence. Several one-word arguments are almost surely an
    unquoted sentence; a bank may not repeat a sentence, not even in other letter case."""
    sentences = [normalise_sentence(a) for a in args]
    if len(sentences) > 1 and all(len(s.split()) == 1 for s in sentences):
        raise TenetError(f'several one-word sentences: did you forget the quotes? (e.g. "{" ".join(sentences)}")')
    check_distinct(sentences)
    return sentences


def load_calibration(path: str | None) -> np.ndarray | None:
    """--calibration FILE.npy -> float32 (n, obs_dim) array (shape checked against the policy later)."""
    if path is None:
        return None
    if not Path(path).is_file():  # a FIFO or device would block the read or never end
        raise TenetError(f"calibration observations '{printable(path)}' is not a regular .npy file")
    try:
        obs = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise TenetError(f"cannot read calibration observations '{printable(path)}': {exc}") from None
    if not isinstance(obs, np.ndarray):
        raise TenetError(f"calibration observations '{printable(path)}' must be one .npy array, not an .npz archive")
    if obs.ndim != 2 or obs.shape[0] == 0 or not np.issubdtype(obs.dtype, np.number):
        raise TenetError(f"calibration observations '{path}' must be a numeric (n, obs_dim) array, got {obs.shape}")
    return obs.astype(np.float32)


def quantize_all(policies: list, calibration: np.ndarray | None, progress: bool = True,
                 prog: str = PROG) -> list[QuantizedPolicy]:
    """int8: each policy quantised on the given observations, else on its instructed task's
    expert states (only then are the dataset and simulator modules imported; collecting them
    is announced on stderr, with a progress bar, unless `progress` is False)."""
    if calibration is not None:
        return [quantize_supplied(p, calibration) for p in policies]
    from tenet.codegen.calibration import quantize_policy

    return [quantize_policy(p, progress=progress, prog=prog) for p in policies]


def export(argv: list[str] | None = None) -> int:
    args = options.from_namespace(ExportOptions, build_parser().parse_args(argv))
    check_text_arguments(args)
    sentences = parse_sentences(args.sentence)
    bank = len(sentences) > 1
    name = check_name(args.name)
    output = check_output_path(args.output, "output")  # a FIFO, device or directory is refused
    fmt = resolve_format(output, args.format)
    if fmt == "onnx" and args.precision != "f32":
        raise TenetError("ONNX export is float32 only (drop --precision int8)")
    if fmt == "onnx" and bank:
        raise TenetError("ONNX export takes one sentence (policy banks are C headers: use a .h output)")
    if args.calibration is not None and args.precision != "int8":
        raise TenetError("--calibration is for --precision int8 only")
    check_mcu_layout(args.mcu_layout, args.precision)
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
            units = quantize_all(policies, calibration, progress=not args.quiet)
            notes = [q.calibration for q in units]
        if bank:
            text = render_bank(units, name=name, filename=output.name, command=command,
                               precision=args.precision, mcu_layout=args.mcu_layout)
        else:
            text = render_header(units[0], name=name, filename=output.name, command=command,
                                 precision=args.precision, mcu_layout=args.mcu_layout)
        data = text.encode("utf-8")
        nbytes = bank_weight_bytes(policies, args.precision, args.mcu_layout)
    else:
        data = onnx_bytes(policies[0], command=command)
        nbytes = 4 * policies[0].param_count
    write_atomic(output, data, "output")

    first = policies[0]
    if not args.quiet:  # every text from the user or the checkpoint through printable()
        kind = f"bank of {len(policies)} policies, " if bank else ""
        print(f"{PROG}: wrote {printable(str(output))} ({fmt}, {kind}{args.precision}, {len(data):,} bytes)")
        print(f"  policy      {first.spec.describe()}, {first.param_count:,} parameters"
              f"{' each' if bank else ''}, {nbytes:,} weight bytes")
        print(f"  checkpoint  {printable(first.checkpoint_path.name)} ({printable(first.suite)}, "
              f"sha256 {first.checkpoint_sha256[:12]}...)")
        for k, policy in enumerate(policies):
            n = policy.nearest
            label = f"  task {k:<6}" if bank else "  nearest   "
            lead = f'"{printable(policy.sentence)}" -> ' if bank else ""
            print(f"{label} {lead}[{printable(n.task)}] \"{printable(n.text)}\" (cosine {n.cosine:.3f})")
            if policy.quantities:
                print(f"  {'':<10} quantities read: {printable(policy.quantities)}")
            if notes:
                print(f"  {'':<10} calibrated on {printable(notes[k])}")
    for policy in policies:
        for note in policy.quantity_notes:
            warn(PROG, note if not bank else f'"{policy.sentence}": {note}')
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
