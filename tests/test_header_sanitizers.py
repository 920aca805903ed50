"""The generated headers under AddressSanitizer and UndefinedBehaviorSanitizer (issue #17).

The float32, int8 and bank headers (float32 and int8) of a random checkpoint are compiled with
`-fsanitize=address,undefined -fno-sanitize-recover=all` by gcc and clang, -O2 -march=native and
no -ffp-contract flag (the header keeps its own float contract), each kernel path on one
compiler or both (SIMD, int8 host loop, portable), and driven from a small C
harness with random observations and the awkward ones: NaN (quiet, signalling, negative), +-Inf,
denormals, +-0, huge values and random bit patterns. Observations and actions live in heap
buffers of exactly their size (one float past the start too, so not 8/16/64-byte aligned): any
read or write past them is an ASan error. Every action must be finite, in [-1, 1] and bit-equal
to the numpy reference of the header's arithmetic; a bank's out-of-range task gives zeros. And
an object compiled by clang -O3 -march=native references no external symbol (`nm -u`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import emit_c, quantize
from tenet.codegen.emulate_f32 import exact_f32_act
from tenet.codegen.instantiate import instantiate
from _helpers import unit

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0:halt_on_error=1",
           "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"}
SENTENCES = ["open the drawer", "close the drawer", "press the button"]

HARNESS_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "policy.h"
#ifdef BANK
#define N_CALLS (P_TASK_COUNT + 2) /* every task, then two out of range */
#else
#define N_CALLS 1
#endif
int main(int argc, char **argv)
{
    /* exactly-sized heap buffers, one float in (not 8/16/64-byte aligned): ASan sees any overrun */
    float *obs_buf = malloc((P_OBS_DIM + 1) * sizeof(float));
    float *act_buf = malloc((P_ACT_DIM + 1) * sizeof(float));
    float *obs = obs_buf + 1, *act = act_buf + 1;
    int c;
    (void)argc; (void)argv;
    if (obs_buf == NULL || act_buf == NULL) return 3;
    while (fread(obs, sizeof(float), P_OBS_DIM, stdin) == P_OBS_DIM) {
        for (c = 0; c < N_CALLS; ++c) {
            memset(act, 0xff, P_ACT_DIM * sizeof(float)); /* NaN bits: every entry must be written */
#ifdef BANK
            P_ACT_TASK(c <= P_TASK_COUNT ? (size_t)c : (size_t)-1, obs, act);
#else
            P_ACT(obs, act);
#endif
            fwrite(act, sizeof(float), P_ACT_DIM, stdout);
        }
    }
    free(obs_buf);
    free(act_buf);
    return 0;
}
"""


@pytest.fixture(scope="module")
def headers(ckpt, tmp_path_factory):
    """kind -> (header text, reference: obs (n, d) -> actions (n, calls * act_dim))."""
    ps = [instantiate(ckpt, s, embedding=unit(60 + k)) for k, s in enumerate(SENTENCES)]
    rng = np.random.default_rng(0)
    cal = [(p.obs_mean + p.obs_std * rng.normal(size=(400, 39))).astype(np.float32) for p in ps]
    qs = [quantize.quantize(p, c, "test calibration") for p, c in zip(ps, cal)]

    def bank_ref(refs):
        def ref(obs):
            zeros = np.zeros((obs.shape[0], 4), np.float32)
            return np.concatenate([r(obs) for r in refs] + [zeros, zeros], axis=1)
        return ref

    return {
        "f32": (emit_c.render_header(ps[0], filename="policy.h"), lambda obs: exact_f32_act(ps[0], obs)),
        "int8": (emit_c.render_header(qs[0], filename="policy.h", precision="int8"), qs[0].act),
        "bank": (emit_c.render_bank(ps, filename="policy.h"),
                 bank_ref([lambda o, p=p: exact_f32_act(p, o) for p in ps])),
        "bank8": (emit_c.render_bank(qs, filename="policy.h", precision="int8"), bank_ref([q.act for q in qs])),
    }


def hostile_obs(mean: np.ndarray, std: np.ndarray, n: int = 4000, seed: int = 1) -> np.ndarray:
    """Ordinary observations, then rows salted with every kind of awkward float32."""
    rng = np.random.default_rng(seed)
    d = mean.shape[0]
    obs = (mean + std * rng.normal(size=(n, d)) * rng.choice([0.5, 1.0, 4.0, 100.0], size=(n, 1))).astype(np.float32)
    specials = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1e-45, -1e-45, 1e-40, -1.17e-38,
                         3.4028235e38, -3.4028235e38, 1e30, -1e30, 1e10, 65504.0], np.float32)
    bits = specials.view(np.uint32).copy()
    signalling = np.array([0x7f800001, 0xffa00000, 0x7fbfffff], np.uint32)  # signalling NaNs
    pool = np.concatenate([bits, signalling]).view(np.float32)
    salt = rng.random((n, d)) < 0.15
    obs[salt] = rng.choice(pool, size=int(salt.sum()))
    obs[: len(pool)] = pool[:, None]  # rows of one special value throughout
    raw = rng.integers(0, 2**32, size=(n // 4, d), dtype=np.uint64).astype(np.uint32).view(np.float32)
    return np.concatenate([obs, raw])  # random bit patterns: NaNs, denormals, huge, all


def _sanitizer_works(cc: str, tmp_path: Path) -> str | None:
    """None if `cc` can build and run a sanitized program here, else why not."""
    if not shutil.which(cc):
        return f"{cc} is not installed"
    src = tmp_path / "probe.c"
    src.write_text("int main(void) { return 0; }\n")
    proc = subprocess.run([cc, *SANITIZE, str(src), "-o", str(tmp_path / "probe")], capture_output=True, text=True)
    if proc.returncode != 0:
        hint = " (Debian: apt-get install libclang-rt-14-dev)" if cc == "clang" else ""
        return f"{cc} cannot link -fsanitize=address,undefined: its sanitizer runtime is missing{hint}"
    return None


# every kernel path once per compiler: the x86 SIMD loops (AVX-512 where this CPU has it), the
# int8 host loop of AVX2 machines (S8_NO_SIMD), the portable loops of microcontrollers
PATHS = {
    "native": [],
    "host": ["-DTENET_POLICY_P_S8_NO_SIMD"],
    "portable": ["-DTENET_POLICY_P_F32_PORTABLE", "-DTENET_POLICY_P_S8_NO_SIMD", "-DTENET_POLICY_P_S8_NO_HOST"],
}


@pytest.mark.parametrize(("cc", "path"), [("gcc", "native"), ("gcc", "portable"), ("clang", "native"),
                                          ("clang", "host")])
def test_headers_under_asan_and_ubsan(tmp_path, headers, ckpt, cc, path):
    why = _sanitizer_works(cc, tmp_path)
    if why:
        pytest.skip(why)
    obs = hostile_obs(np.asarray(ckpt.obs_mean, np.float32), np.asarray(ckpt.obs_std, np.float32))
    for kind, (text, reference) in headers.items():
        d = tmp_path / kind
        d.mkdir()
        (d / "policy.h").write_text(text, encoding="utf-8")
        bank = kind.startswith("bank")
        config = ["-DP_OBS_DIM=TENET_POLICY_OBS_DIM", "-DP_ACT_DIM=TENET_POLICY_ACT_DIM"]
        config += (["-DBANK", "-DP_TASK_COUNT=TENET_POLICY_TASK_COUNT", "-DP_ACT_TASK=tenet_policy_act_task"] if bank
                   else ["-DP_ACT=tenet_policy_act"])
        (d / "harness.c").write_text(HARNESS_C)
        exe = d / f"harness_{cc}"
        proc = subprocess.run([cc, *STRICT, "-O2", "-march=native", *PATHS[path], *SANITIZE, *config, "harness.c",
                               "-o", str(exe)],
                              cwd=d, capture_output=True, text=True)
        assert proc.returncode == 0, f"{cc} {kind}: {proc.stderr[:3000]}"
        run = subprocess.run([str(exe)], input=obs.tobytes(), capture_output=True, env={**os.environ, **SAN_ENV},
                             timeout=120)
        assert run.returncode == 0, f"{cc} {kind}: exit {run.returncode}\n{run.stderr.decode(errors='replace')[-4000:]}"
        assert b"runtime error" not in run.stderr and b"Sanitizer" not in run.stderr, run.stderr[-4000:]
        got = np.frombuffer(run.stdout, np.float32).reshape(obs.shape[0], -1)
        assert np.all(np.isfinite(got)) and np.all(np.abs(got) <= 1.0), f"{cc} {kind}: action out of [-1, 1]"
        with np.errstate(all="ignore"):
            want = np.asarray(reference(obs), np.float32)
        bad = np.argwhere(got.view(np.uint32) != want.view(np.uint32))
        assert bad.size == 0, (f"{cc} {kind}: {len(bad)} actions differ from the reference, first at "
                               f"{bad[:3].tolist()}: {got[tuple(bad[0])]!r} vs {want[tuple(bad[0])]!r}")


def test_clang_native_objects_call_nothing(tmp_path, headers):
    if not shutil.which("clang"):
        pytest.skip("clang is not installed")
    for kind, (text, _) in headers.items():
        (tmp_path / f"{kind}.h").write_text(text, encoding="utf-8")
        call = "tenet_policy_act_task(t, o, a)" if kind.startswith("bank") else "(void)t; tenet_policy_act(o, a)"
        (tmp_path / f"{kind}.c").write_text(f'#include "{kind}.h"\n'
                                            f"void ctl(size_t t, const float *o, float *a) {{ {call}; }}\n")
        for defines in ([], ["-DTENET_POLICY_P_S8_NO_SIMD"]):  # the AVX-512 loop, then the host loop
            proc = subprocess.run(["clang", *STRICT, "-O3", "-march=native", *defines, "-c", f"{kind}.c", "-o",
                                   f"{kind}.o"], cwd=tmp_path, capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr[:3000]
            out = subprocess.run(["nm", "-u", f"{kind}.o"], cwd=tmp_path, capture_output=True, text=True,
                                 check=True).stdout
            assert out.split() == [], f"{kind} {defines}: undefined symbols {out.split()}"
