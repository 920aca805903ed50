"""`tenet-export` as a user runs it: output, determinism, bad input (exit 2, one line, no file)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXPORT = [sys.executable, "-m", "tenet.codegen.cli"]


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory) -> Path:
    from tenet.checkpoint import random_checkpoint

    return random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.safetensors", suite="mt10")


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([*EXPORT, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=120)


def stderr_lines(proc) -> list[str]:
    # transformers may draw a progress bar on stderr while loading; it is not our message
    return [l for l in proc.stderr.splitlines() if l.strip() and "Loading weights" not in l]


def test_export_twice_is_byte_identical_and_reports(tmp_path, ckpt_path):
    out = tmp_path / "policy.h"
    args = ["pick the puck", "-o", "policy.h", "--checkpoint", str(ckpt_path)]
    first = run(args, tmp_path)
    assert first.returncode == 0, first.stderr
    data = out.read_bytes()
    assert "43,652 parameters" in first.stdout and "174,608 weight bytes" in first.stdout
    assert "nearest" in first.stdout and "cosine" in first.stdout
    # the random checkpoint's training texts are "random task N": the sentence is an extrapolation
    assert any("extrapolation" in l for l in stderr_lines(first))
    second = run(args, tmp_path)
    assert second.returncode == 0, second.stderr
    assert out.read_bytes() == data
    assert b'"pick the puck"' in data
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temp files left behind"


def test_onnx_format_from_suffix(tmp_path, ckpt_path):
    proc = run(["reach the goal", "-o", "p.onnx", "--checkpoint", str(ckpt_path), "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    import onnx

    onnx.checker.check_model(onnx.load(str(tmp_path / "p.onnx")))


BAD = {
    "empty sentence": ([""], "sentence is empty"),
    "whitespace sentence": (["   \t "], "sentence is empty"),
    "bad name": (["reach", "--name", "1policy"], "--name"),
    "keyword name": (["reach", "--name", "static"], "keyword"),
    "missing output dir": (["reach", "-o", "nodir/sub/p.h"], "does not exist"),
    "unknown suffix": (["reach", "-o", "p.txt"], "format"),
    "unquoted words": (["reach", "the", "goal"], "several one-word sentences: did you forget the quotes?"),
    "duplicate bank sentence": (["reach the goal", "open the door", "reach  the goal"], "duplicate sentence"),
    "int8 onnx": (["reach", "--precision", "int8", "-o", "p.onnx"], "float32 only"),
    "int8 without calibration data": (["reach", "--precision", "int8"], "calibration data cannot be obtained"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_fails_cleanly(tmp_path, ckpt_path, case):
    extra, message = BAD[case]
    args = list(extra)
    if "-o" not in args:
        args += ["-o", "p.h"]
    existing = tmp_path / "p.h"
    existing.write_text("previous export\n")
    proc = run([*args, "--checkpoint", str(ckpt_path)], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = stderr_lines(proc)
    assert len(lines) == 1 and lines[0].startswith("tenet-export: error: ") and message in lines[0], lines
    assert existing.read_text() == "previous export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.h"]


def _checkpoint_cases(tmp_path: Path) -> dict[str, tuple[str, str]]:
    from tenet.checkpoint import random_checkpoint

    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"\x00garbage" * 100)
    wrong = random_checkpoint(tmp_path / "wrong.safetensors", suite="mt10", obs_dim=20, act_dim=6)
    return {
        "missing": (str(tmp_path / "nope.safetensors"), "does not exist"),
        "corrupt": (str(corrupt), "corrupt"),
        "wrong dims": (str(wrong), "suite mt10 has 39 observations"),
    }


def test_bad_checkpoints_fail_cleanly(tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "p.h").write_text("previous export\n")
    for case, (ckpt, message) in _checkpoint_cases(tmp_path).items():
        proc = run(["reach the goal", "-o", "p.h", "--checkpoint", ckpt], out_dir)
        lines = stderr_lines(proc)
        assert proc.returncode == 2, (case, proc.stderr)
        assert len(lines) == 1 and message in lines[0], (case, lines)
        assert sorted(p.name for p in out_dir.iterdir()) == ["p.h"], case
        assert (out_dir / "p.h").read_text() == "previous export\n", case


def test_unwritable_output_dir(tmp_path, ckpt_path):
    if os.geteuid() == 0:
        target = "/proc/tenet_policy.h"  # root ignores mode bits; /proc refuses new files to anyone
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        target = str(locked / "p.h")
    proc = run(["reach", "-o", target, "--checkpoint", str(ckpt_path)], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1 and "error" in lines[0], proc.stderr
    assert not Path(target).exists()


def test_extrapolation_threshold_separates():
    """The warning threshold sits between held-out phrasings of MT10 tasks and unrelated text."""
    from tenet.codegen.instantiate import EXTRAPOLATION_COSINE
    from tenet.suites import get_suite
    from tenet.text import load_encoder

    suite = get_suite("mt10")
    enc = load_encoder("minilm")
    train = enc.embed([d for t in suite.task_names for d in suite.descriptions(t, "l0")])
    held_out = enc.embed([d for t in suite.task_names for lvl in ("l0_test", "l1") for d in suite.descriptions(t, lvl)])
    unrelated = enc.embed(["bake a chocolate cake", "what is the weather today", "translate this into French",
                           "the stock market fell sharply", "write a poem about autumn"])
    best_held_out = (held_out @ train.T).max(axis=1)
    best_unrelated = (unrelated @ train.T).max(axis=1)
    assert np.quantile(best_held_out, 0.05) > EXTRAPOLATION_COSINE, np.sort(best_held_out)[:10]
    assert best_unrelated.max() < EXTRAPOLATION_COSINE, best_unrelated


def test_shipped_checkpoint_export(tmp_path):
    from tenet.errors import TenetError
    from tenet.pretrained import default_checkpoint_path

    try:
        default_checkpoint_path("mt50")
    except TenetError as exc:
        print(f"skipping: {exc}")
        pytest.skip(f"shipped mt50 checkpoint absent: {exc}")
    proc = run(["pick the puck and place it", "-o", "policy.h"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "nearest" in proc.stdout
    text = (tmp_path / "policy.h").read_text()
    assert "Suite:         mt50" in text
