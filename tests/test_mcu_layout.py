"""`tenet-export --mcu-layout speed`: int8 weights pre-widened to int16 in the W16 LAYOUT
(runtime_c/tenet_s8.h) for the Cortex-M DSP loop. The header must give the numpy reference's bits
(tenet.codegen.quantize) on every path that reads that layout -- the portable loop of hosts and the
DSP loop on emulated instructions -- for the shipped 39-256-128-4 shape and for widths that leave
1, 2 and 3 outputs after the blocks of four; the default layout's DSP loop is checked on the same
odd widths. Tolerance 0 LSB: same integers, same float32 operations. Plus the layout's index
formula, the CLI contract and warning-free builds (gcc, clang, g++, arm-none-eabi-gcc with no
external symbol). On the microcontroller itself: tests/test_bench_mcu.py."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import emit_c, quantize
from tenet.codegen.instantiate import instantiate
from tenet.errors import TenetError
from tenet.policy import PolicySpec
from _helpers import unit

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
ARM_M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]


def synthetic_obs(policy, n: int, seed: int, spread: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (policy.obs_mean + spread * policy.obs_std * rng.normal(size=(n, policy.spec.obs_dim))).astype(np.float32)


def mixed_obs(policy) -> np.ndarray:
    """Ordinary, wide and non-finite observations (saturation, clamping, the NaN -> mean rule)."""
    obs = np.concatenate([synthetic_obs(policy, 400, 3), synthetic_obs(policy, 200, 4, spread=4.0)])
    obs[::7] *= 1e3
    obs[1::11, 0] = np.nan
    obs[2::13, -1] = np.inf
    obs[3::17, 1 % policy.spec.obs_dim] = -np.inf
    return obs


@pytest.fixture(scope="module")
def policy(ckpt):
    return instantiate(ckpt, "reach the goal", embedding=unit(0))


@pytest.fixture(scope="module")
def odd_policy(policy):
    """13 -> 37 -> 22 -> 3: every layer's width leaves 1, 2 or 3 outputs after the blocks of 4, and
    the first row is padded (13 -> 16)."""
    spec = PolicySpec(obs_dim=13, act_dim=3, hidden=(37, 22))
    rng = np.random.default_rng(5)
    flat = (rng.normal(size=spec.param_count) * 0.3).astype(np.float32)
    return dataclasses.replace(policy, spec=spec, flat=flat, obs_mean=rng.normal(size=13).astype(np.float32),
                               obs_std=rng.uniform(0.5, 2.0, size=13).astype(np.float32))


def quantized_of(p):
    return quantize.quantize(p, synthetic_obs(p, 400, 1), "400 synthetic observations (test)")


@pytest.fixture(scope="module")
def quantized(policy):
    return quantized_of(policy)


@pytest.fixture(scope="module")
def odd_quantized(odd_policy):
    return quantized_of(odd_policy)


def test_w16_layout_places_every_weight() -> None:
    """w[4 * (o // 4) * row + 4 * (g * nb + k) + m] = W[o][4g + (0, 2, 1, 3)[m]], nb = outputs of o's block."""
    rng = np.random.default_rng(0)
    for n_out, row in ((1, 4), (3, 8), (4, 4), (7, 12), (37, 16), (256, 40)):
        w = rng.integers(-127, 128, size=(n_out, row)).astype(np.int8)
        flat = emit_c.w16_layout(w)
        assert flat.dtype == np.int16 and flat.shape == (n_out * row,)
        for o in range(n_out):
            first, k = o - o % 4, o % 4
            nb = min(4, n_out - first)
            for i in range(row):
                g, j = divmod(i, 4)
                m = (0, 2, 1, 3).index(j)
                assert flat[first * row + 4 * (g * nb + k) + m] == w[o, i], (n_out, row, o, i)


def internals_c(q, suffix: str) -> str:
    """A C program that prints every intermediate integer (x, each hidden layer) and the action,
    layer by layer through the header's kernels, then the public function's action."""
    layers = q.layers
    lines = ["#include <stdio.h>", '#include "tenet_policy.h"', "int main(void)", "{",
             "    float obs[TENET_POLICY_OBS_DIM], act[TENET_POLICY_ACT_DIM];",
             "    int8_t x[TENET_POLICY_P_L0_ROW];"]
    for k, l in enumerate(layers[:-1]):
        lines.append(f"    int8_t h{k}[TENET_POLICY_P_L{k + 1}_ROW];")
    lines += ["    uint32_t scratch[TENET_POLICY_P_SCRATCH_WORDS];",
              "    const tenet_policy_p_params *prm = &tenet_policy_p_tasks[0];", "    size_t k;",
              "    while (fread(obs, sizeof obs, 1, stdin) == 1) {",
              "        for (k = 0; k < TENET_POLICY_P_L0_ROW; ++k) x[k] = 0;"]
    for k, l in enumerate(layers[:-1]):
        lines.append(f"        for (k = 0; k < TENET_POLICY_P_L{k + 1}_ROW; ++k) h{k}[k] = 0;")
    lines.append("        tenet_policy_p_quantize_input_s8(obs, tenet_policy_p_obs_mean, prm->in_mul, "
                 "TENET_POLICY_OBS_DIM, x);")
    src = "x"
    for k, l in enumerate(layers):
        if l.relu:
            lines.append(f"        tenet_policy_p_dense_relu_s8{suffix}({src}, TENET_POLICY_P_L{k}_ROW, prm->w{k}, "
                         f"prm->b{k}, prm->m{k}, prm->s{k}, TENET_POLICY_P_L{k}_OUT, scratch, h{k});")
            src = f"h{k}"
        else:
            lines.append(f"        tenet_policy_p_dense_out_s8{suffix}({src}, TENET_POLICY_P_L{k}_ROW, prm->w{k}, "
                         f"prm->b{k}, prm->deq, TENET_POLICY_ACT_DIM, scratch, act);")
    lines.append("        fwrite(x, 1, TENET_POLICY_OBS_DIM, stdout);")
    for k, l in enumerate(layers[:-1]):
        lines.append(f"        fwrite(h{k}, 1, TENET_POLICY_P_L{k}_OUT, stdout);")
    lines += ["        fwrite(act, sizeof act, 1, stdout);", "        tenet_policy_act(obs, act);",
              "        fwrite(act, sizeof act, 1, stdout);", "    }", "    return 0;", "}", ""]
    return "\n".join(lines)


def check_every_bit(tmp_path: Path, q, layout: str, flags: list[str], cc: str = "gcc") -> None:
    (tmp_path / "tenet_policy.h").write_text(emit_c.render_header(q, filename="tenet_policy.h", command="pytest",
                                                                    precision="int8", mcu_layout=layout))
    (tmp_path / "internals.c").write_text(internals_c(q, "w16" if layout == "speed" else ""))
    exe = tmp_path / "internals"
    proc = subprocess.run([cc, *STRICT, *flags, f"-I{tmp_path}", str(tmp_path / "internals.c"), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:3000]
    obs = mixed_obs(q.policy)
    out = subprocess.run([str(exe)], input=np.ascontiguousarray(obs, np.float32).tobytes(), capture_output=True,
                         check=True).stdout
    fields = [("x", "i1", q.policy.spec.obs_dim)]
    fields += [(f"h{k}", "i1", l.n_out) for k, l in enumerate(q.layers[:-1])]
    fields += [("act", "<f4", q.policy.spec.act_dim), ("pub", "<f4", q.policy.spec.act_dim)]
    got = np.frombuffer(out, dtype=np.dtype(fields), count=obs.shape[0])
    ref = q.forward(obs)
    mismatches = []
    for name in ["x"] + [f"h{k}" for k in range(len(q.layers) - 1)]:
        want = ref[name][:, : got[name].shape[1]]
        for idx in np.argwhere(got[name].astype(np.int32) != want):
            mismatches.append(f"{name}{tuple(int(i) for i in idx)}: C {got[name][tuple(idx)]} numpy {want[tuple(idx)]}")
    for name in ("act", "pub"):
        for idx in np.argwhere(got[name].view(np.uint32) != ref["act"].view(np.uint32)):
            mismatches.append(f"{name}{tuple(int(i) for i in idx)}: C {got[name][tuple(idx)]!r} "
                              f"numpy {ref['act'][tuple(idx)]!r}")
    for line in mismatches[:50]:
        print("MISMATCH", line)
    assert not mismatches, f"{len(mismatches)} mismatches ({layout}, {' '.join(flags)}), first: {mismatches[:5]}"


PATHS = [("portable -O2", ["-O2"]), ("portable -O3 -march=native", ["-O3", "-march=native"]),
         ("dsp-emulated -O2", ["-O2", "-DTENET_POLICY_P_S8_EMULATE_DSP"])]


@pytest.mark.parametrize("label,flags", PATHS, ids=[p[0] for p in PATHS])
def test_speed_layout_matches_numpy(tmp_path, quantized, label, flags) -> None:
    check_every_bit(tmp_path, quantized, "speed", flags)


@pytest.mark.parametrize("layout", ["speed", "size"])
@pytest.mark.parametrize("label,flags", [PATHS[0], PATHS[2]], ids=[PATHS[0][0], PATHS[2][0]])
def test_odd_widths_match_numpy(tmp_path, odd_quantized, layout, label, flags) -> None:
    """Blocks of four and the 1-3 outputs after them, in both layouts, portable and DSP loops."""
    check_every_bit(tmp_path, odd_quantized, layout, flags)


def test_speed_header_text_and_size(quantized) -> None:
    speed = emit_c.render_header(quantized, filename="p.h", command="pytest", precision="int8", mcu_layout="speed")
    size = emit_c.render_header(quantized, filename="p.h", command="pytest", precision="int8")
    assert "static const int16_t tenet_policy_p_t0_w0[" in speed and "W16 LAYOUT" in speed
    assert "tenet_policy_p_dense_relu_s8w16(x," in speed and "static const int8_t tenet_policy_p_t0_w0[" in size
    assert speed == emit_c.render_header(quantized, filename="p.h", command="pytest", precision="int8",
                                         mcu_layout="speed")  # deterministic
    stored = sum(l.n_out * l.row for l in quantized.layers)
    size_bytes = emit_c.weight_bytes(quantized.policy, "int8")
    assert emit_c.weight_bytes(quantized.policy, "int8", "speed") == size_bytes + stored
    assert f"Weights and constants: {quantized.weight_bytes + stored + 4 * 39} bytes" in speed
    with pytest.raises(TenetError, match="--mcu-layout speed is for --precision int8 only"):
        emit_c.render_header(quantized.policy, precision="f32", mcu_layout="speed")
    with pytest.raises(TenetError, match="unknown --mcu-layout"):
        emit_c.render_header(quantized, precision="int8", mcu_layout="fast")
    bank = emit_c.render_bank([quantized, quantized_of(dataclasses.replace(quantized.policy, sentence="reach far"))],
                              name="bank", precision="int8", mcu_layout="speed")
    assert "static const int16_t bank_p_t1_w2[" in bank


def test_cli_mcu_layout(tmp_path, ckpt, policy) -> None:
    np.save(tmp_path / "cal.npy", synthetic_obs(policy, 300, 9))
    base = [sys.executable, "-m", "tenet.codegen.cli", "reach the goal", "--checkpoint", str(ckpt.path)]
    proc = subprocess.run([*base, "-o", "s.h", "--precision", "int8", "--calibration", "cal.npy",
                           "--mcu-layout", "speed"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "90,684 weight bytes" in proc.stdout  # 47,164 + one more byte for each of the 43,520 stored weights
    text = (tmp_path / "s.h").read_text()
    assert "int16_t tenet_policy_p_t0_w1[" in text and "--mcu-layout speed" in text  # the command is in the header
    bad = subprocess.run([*base, "-o", "f.h", "--mcu-layout", "speed"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "--mcu-layout speed is for --precision int8 only" in bad.stderr
    assert not (tmp_path / "f.h").exists()


@pytest.mark.parametrize("layout", ["speed", "size"])
def test_int8_header_builds_everywhere_without_calls(tmp_path, quantized, layout) -> None:
    """Strict C99 (gcc, clang, -O0..-O3), C++ (g++), and arm-none-eabi-gcc for Cortex-M4 at -O2/-Os
    with the DSP loop in the object and no external symbol (a no-libc image links it), and for a
    32-bit A-profile core in A32 code (-marm: LDRD there needs an even/odd register pair, so the
    DSP loop loads its words from C)."""
    (tmp_path / "p.h").write_text(emit_c.render_header(quantized, filename="p.h", precision="int8", mcu_layout=layout))
    (tmp_path / "use.c").write_text('#include "p.h"\nvoid use(const float *o, float *a);\n'
                                    "void use(const float *o, float *a) { tenet_policy_act(o, a); }\n")
    (tmp_path / "use.cpp").write_text((tmp_path / "use.c").read_text())
    builds = [(cc, [*STRICT, opt]) for cc in ("gcc", "clang") for opt in ("-O0", "-O2", "-O3")]
    builds.append(("g++", ["-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2"]))
    builds += [("arm-none-eabi-gcc", [*STRICT, *ARM_M4, opt]) for opt in ("-O2", "-Os")]
    builds.append(("arm-none-eabi-gcc", [*STRICT, "-mcpu=cortex-a7", "-marm", "-mfloat-abi=hard", "-mfpu=vfpv4",
                                         "-O2"]))
    ran = 0
    for cc, flags in builds:
        if not shutil.which(cc):
            continue
        src = "use.cpp" if cc == "g++" else "use.c"
        proc = subprocess.run([cc, *flags, "-c", src, "-o", "use.o"], cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, f"{cc} {' '.join(flags)}: {proc.stderr[:2000]}"
        if cc.startswith("arm-"):
            undefined = subprocess.run(["arm-none-eabi-nm", "-u", "use.o"], cwd=tmp_path, capture_output=True,
                                       text=True, check=True).stdout.split()
            assert undefined == [], f"{cc} {' '.join(flags)} references {undefined}"
            dis = subprocess.run(["arm-none-eabi-objdump", "-d", "use.o"], cwd=tmp_path, capture_output=True,
                                 text=True, check=True).stdout
            assert "\tsmlad\t" in dis and ("\tldrd\t" in dis or "-marm" in flags)
        ran += 1
    assert ran >= 3
