"""`tenet-export SENTENCE... -o OUT`: one sentence -> a C header (or ONNX model) of its policy.

Heavy modules (torch, transformers) are imported only after the arguments and the output path
have been checked, so a mistake is reported at once, and nothing simulator-related is imported.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
from pathlib import Path

from tenet.errors import TenetError

PROG = "tenet-export"
FORMATS = ("c", "onnx")
_SUFFIX_FORMAT = {".h": "c", ".hpp": "c", ".onnx": "onnx"}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Turn a task sentence into a dependency-free C99 header (or ONNX model) of its policy.",
        epilog='example: tenet-export pick the puck and place it -o policy.h   (quotes optional)',
    )
    p.add_argument("sentence", nargs="+", help="the task in words; several words are joined with spaces")
    p.add_argument("-o", "--output", required=True, help="output file (.h for C, .onnx for ONNX)")
    p.add_argument("--checkpoint", default="mt50", help="shipped checkpoint name or a path (default: mt50)")
    p.add_argument("--encoder", default=None,
                   help="local directory of the checkpoint's text encoder, if it lives elsewhere than recorded")
    p.add_argument("--precision", default="f32", choices=("f32", "int8"), help="weight precision (default f32)")
    p.add_argument("--name", default="tenet_policy",
                   help="C prefix: NAME_act(), NAME_OBS_DIM, ... (default tenet_policy)")
    p.add_argument("--format", default=None, choices=FORMATS, help="output format (default: from the -o suffix)")
    p.add_argument("-q", "--quiet", action="store_true", help="print only warnings and errors")
    return p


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


def export(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from tenet.codegen.emit_c import check_name
    from tenet.codegen.instantiate import EXTRAPOLATION_COSINE, normalise_sentence

    sentence = normalise_sentence(args.sentence)
    name = check_name(args.name)
    output = check_output(Path(args.output))
    fmt = resolve_format(output, args.format)
    if args.precision == "int8" and fmt == "c":
        from tenet.codegen.emit_c import _context_int8  # raises the "not implemented yet" error

        _context_int8(None, {})
    if fmt == "onnx" and args.precision != "f32":
        raise TenetError("ONNX export is float32 only (drop --precision int8)")
    command = shlex.join([PROG, *(argv if argv is not None else sys.argv[1:])])

    from tenet.cli import limit_threads, warn

    limit_threads(1)
    from tenet.codegen import instantiate as inst

    ckpt = inst.load(args.checkpoint)
    policy = inst.instantiate(ckpt, sentence, encoder=args.encoder, prog=PROG)
    if fmt == "c":
        from tenet.codegen.emit_c import render_header, weight_bytes

        data = render_header(policy, name=name, filename=output.name, command=command,
                             precision=args.precision).encode("utf-8")
        nbytes = weight_bytes(policy, args.precision)
    else:
        from tenet.codegen.emit_onnx import onnx_bytes

        data = onnx_bytes(policy, command=command)
        nbytes = 4 * policy.param_count
    write_atomic(output, data)

    n = policy.nearest
    if not args.quiet:
        print(f"{PROG}: wrote {output} ({fmt}, {args.precision}, {len(data):,} bytes)")
        print(f"  policy      {policy.spec.describe()}, {policy.param_count:,} parameters, {nbytes:,} weight bytes")
        print(f"  checkpoint  {policy.checkpoint_path.name} ({policy.suite}, sha256 {policy.checkpoint_sha256[:12]}...)")
        print(f"  nearest     [{n.task}] \"{n.text}\" (cosine {n.cosine:.3f})")
    if n.cosine < EXTRAPOLATION_COSINE:
        warn(PROG, f"the sentence is unlike every training description (best cosine {n.cosine:.2f} < "
                   f"{EXTRAPOLATION_COSINE}): the policy is an extrapolation")
    return 0


def export_main(argv: list[str] | None = None) -> None:
    from tenet.cli import run_main

    run_main(export, PROG, argv)


if __name__ == "__main__":
    export_main()
