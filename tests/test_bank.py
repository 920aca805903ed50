"""Policy banks: one header, one shared kernel, one weight set per sentence, selected by index.

Each task of a bank must compute exactly the bits of the single-sentence export of its sentence
(float32 and int8), out-of-range tasks give zeros, the sentence table survives any text, and two
banks (plus a plain header) share one translation unit.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from tenet.codegen import emit_c, host, quantize
from tenet.codegen.instantiate import instantiate
from tenet.errors import TenetError
from _helpers import unit

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
SENTENCES = ["open the drawer", "close the drawer", 'press the "red" button?? \\ now', "öffne die Tür"]


@pytest.fixture(scope="module")
def policies(ckpt):
    return [instantiate(ckpt, s, embedding=unit(10 + k)) for k, s in enumerate(SENTENCES)]


def calib(policy, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (policy.obs_mean + policy.obs_std * rng.normal(size=(300, 39))).astype(np.float32)


@pytest.fixture(scope="module")
def quantized(policies):
    return [quantize.quantize(p, calib(p, k), "test") for k, p in enumerate(policies)]


def units(precision, policies, quantized):
    return quantized if precision == "int8" else policies


def sample_obs(seed: int = 0) -> np.ndarray:
    obs = np.random.default_rng(seed).normal(size=(300, 39)).astype(np.float32) * 2
    obs[::17, 3] = np.nan
    return obs


@pytest.mark.parametrize("precision", ["f32", "int8"])
def test_each_task_equals_its_single_export(tmp_path, policies, quantized, precision):
    us = units(precision, policies, quantized)
    bank = tmp_path / "bank.h"
    bank.write_text(emit_c.render_bank(us, name="bank", filename=bank.name, command="pytest", precision=precision))
    cbank = host.load_header(bank)
    assert cbank.task_count == len(SENTENCES)
    obs = sample_obs()
    for k, u in enumerate(us):
        single = tmp_path / f"single{k}.h"
        single.write_text(emit_c.render_header(u, filename=single.name, command="pytest", precision=precision))
        csingle = host.load_header(single)
        want = csingle.batch(obs)
        got = np.stack([cbank.act_task(k, o) for o in obs])
        bad = np.argwhere(got.view(np.uint32) != want.view(np.uint32))
        for i, j in bad[:20]:
            print(f"MISMATCH task {k} obs {i} act[{j}]: bank {got[i, j]!r} single {want[i, j]!r}")
        assert len(bad) == 0, f"task {k}: {len(bad)} mismatches"
    # different sentences are different policies, and task 0 is the harness' plain act
    assert not np.array_equal(cbank.act_task(0, obs[0]), cbank.act_task(1, obs[0]))
    np.testing.assert_array_equal(cbank(obs[0]), cbank.act_task(0, obs[0]))
    for task in (len(SENTENCES), len(SENTENCES) + 5, 2**40):
        assert np.all(cbank.act_task(task, obs[0]) == 0.0)


TU = r"""
#include <stdio.h>
#include <string.h>
#include "bank_a.h"
#include "bank_b.h"
#include "plain.h"
int main(void)
{
    float obs[BANK_A_OBS_DIM] = {0}, a[BANK_A_ACT_DIM], b[BANK_B_ACT_DIM], c[PLAIN_ACT_DIM];
    size_t k;
    bank_a_act_task(1, obs, a);
    bank_b_act_task(0, obs, b);
    plain_act(obs, c);
    for (k = 0; k < BANK_A_TASK_COUNT; ++k) printf("%s\n", bank_a_task_sentences[k]);
    for (k = 0; k < BANK_B_TASK_COUNT; ++k) printf("%s\n", bank_b_task_sentence(k));
    if (bank_a_task_sentence(BANK_A_TASK_COUNT) != NULL) return 3;
    printf("%d %d %d\n", BANK_A_TASK_COUNT, BANK_B_TASK_COUNT, BANK_A_PARAM_COUNT == PLAIN_PARAM_COUNT);
    return (a[0] >= -1.0f && a[0] <= 1.0f && b[0] >= -1.0f && c[0] <= 1.0f) ? 0 : 1;
}
"""


@pytest.mark.parametrize("cc", ["gcc", "clang", "g++"])
def test_two_banks_and_a_plain_header_in_one_translation_unit(tmp_path, policies, quantized, cc):
    if not shutil.which(cc):
        pytest.skip(f"{cc} is not installed")
    (tmp_path / "bank_a.h").write_text(emit_c.render_bank(quantized, name="bank_a", filename="bank_a.h",
                                                          precision="int8"))
    (tmp_path / "bank_b.h").write_text(emit_c.render_bank(policies[:2], name="bank_b", filename="bank_b.h"))
    (tmp_path / "plain.h").write_text(emit_c.render_header(policies[0], name="plain", filename="plain.h"))
    cxx = cc.endswith("++")
    src = tmp_path / ("tu.cpp" if cxx else "tu.c")
    src.write_text(TU)
    flags = ["-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror"] if cxx else STRICT
    exe = tmp_path / f"tu_{cc}"
    proc = subprocess.run([cc, *flags, "-O2", str(src), "-o", str(exe)], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[:3000]
    run = subprocess.run([str(exe)], capture_output=True)
    assert run.returncode == 0, run
    lines = run.stdout.decode("utf-8").splitlines()
    assert lines[: len(SENTENCES)] == SENTENCES  # quotes, backslash, trigraph-like ?? and UTF-8 intact
    assert lines[len(SENTENCES) : len(SENTENCES) + 2] == SENTENCES[:2]
    assert lines[-1] == f"{len(SENTENCES)} 2 1"


def test_bank_header_text_and_errors(policies, quantized):
    text = emit_c.render_bank(quantized, name="bank", precision="int8")
    head = text.split("*/", 1)[0]
    for k, s in enumerate(SENTENCES[:2]):
        assert f'Task {k}:        "{s}"' in head
    assert "#define BANK_TASK_COUNT 4" in text
    assert "static const char *const bank_task_sentences[BANK_TASK_COUNT]" in text
    assert "static inline void bank_act_task(size_t task, const float *obs, float *act)" in text
    assert text.count("TENET-KERNELS") == 0 and text.count("static inline void bank_p_dense_relu_s8(") == 1
    assert text == emit_c.render_bank(quantized, name="bank", precision="int8")  # deterministic
    f32 = emit_c.render_bank(policies, name="bank")
    assert f32.count("static inline void bank_p_dense_f32(") == 1 and "Precision:     float32" in f32
    with pytest.raises(TenetError, match="duplicate sentence"):
        emit_c.render_bank([policies[0], policies[1], policies[0]])


def run_cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "tenet.codegen.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_cli_bank_f32_and_int8(tmp_path, ckpt):
    ok = run_cli(["open the drawer", "close the drawer", "-o", "bank.h", "--checkpoint", str(ckpt.path), "--name",
                  "drawers"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert "bank of 2 policies" in ok.stdout and "349,216 weight bytes" in ok.stdout
    text = (tmp_path / "bank.h").read_text()
    assert "drawers_act_task" in text and "#define DRAWERS_TASK_COUNT 2" in text
    cal = np.random.default_rng(0).normal(size=(100, 39)).astype(np.float32)
    np.save(tmp_path / "cal.npy", cal)
    ok8 = run_cli(["open the drawer", "close the drawer", "-o", "bank8.h", "--checkpoint", str(ckpt.path),
                   "--precision", "int8", "--calibration", "cal.npy"], tmp_path)
    assert ok8.returncode == 0, ok8.stderr
    assert "94,328 weight bytes" in ok8.stdout
    cb = host.load_header(tmp_path / "bank8.h")
    assert cb.task_count == 2
    for args, message in (
        (["open", "close"], "several one-word sentences: did you forget the quotes?"),
        (["open the drawer", "open  the drawer"], "duplicate sentence in the bank"),
        (["open the drawer", "close the drawer", "-o", "b.onnx"], "ONNX export takes one sentence"),
    ):
        if "-o" not in args:
            args = [*args, "-o", "b.h"]
        bad = run_cli([*args, "--checkpoint", str(ckpt.path)], tmp_path)
        assert bad.returncode == 2 and message in bad.stderr, bad.stderr
    assert not (tmp_path / "b.h").exists()
