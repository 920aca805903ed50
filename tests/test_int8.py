"""int8 export: the C header equals the numpy reference (tenet.codegen.quantize) bit for bit --
every integer of every layer and the final floats -- on random, adversarial and real inputs, with
the portable loop and with the DSP loop on emulated SXTB16/SMLAD; plus the header contract.

Tolerance is 0 LSB: both sides run the same integer arithmetic and the same float32 operations in
the same order, so any difference is a rounding-rule mismatch, the bug this file exists to catch.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import calibration, emit_c, host, quantize
from tenet.codegen.instantiate import Nearest, instantiate
from _helpers import unit

ROOT = Path(__file__).resolve().parents[1]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]


@pytest.fixture(scope="module")
def policy(ckpt):
    return instantiate(ckpt, "reach the goal", embedding=unit(0))


def synthetic_obs(policy, n: int, seed: int, spread: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (policy.obs_mean + spread * policy.obs_std * rng.normal(size=(n, policy.spec.obs_dim))).astype(np.float32)


@pytest.fixture(scope="module")
def quantized(policy):
    return quantize.quantize(policy, synthetic_obs(policy, 400, 1), "400 synthetic observations (test)")


def recorded_obs() -> np.ndarray:
    """The firmware's recording of real reach-v3 observations (exact float32 bit patterns)."""
    rec = json.loads((ROOT / "firmware_examples" / "data" / "reach-v3.json").read_text())
    bits = np.array([[int(v, 16) for v in row] for row in rec["obs_bits"]], dtype=np.uint32)
    return bits.view(np.float32)


def adversarial_obs(policy, n: int = 600) -> np.ndarray:
    """Wide, extreme and non-finite inputs: saturation, clamping and the NaN -> mean rule."""
    obs = synthetic_obs(policy, n, 7, spread=4.0)
    rng = np.random.default_rng(8)
    obs[::5] *= 1e3
    obs[1::9] = np.float32(3e38) * np.sign(rng.normal(size=(len(obs[1::9]), obs.shape[1]))).astype(np.float32)
    obs[2::7, rng.integers(0, obs.shape[1])] = np.nan
    obs[3::11, 5] = np.inf
    obs[4::13, 6] = -np.inf
    obs[5] = np.nan
    return obs


def report(name: str, got: np.ndarray, want: np.ndarray) -> list[str]:
    """Every mismatch (position, actual, reference), CMSIS-NN validate() style."""
    bad = np.argwhere(got != want)
    lines = [f"{name}{tuple(int(i) for i in idx)}: C {got[tuple(idx)]!r} numpy {want[tuple(idx)]!r}" for idx in bad]
    for line in lines:
        print("MISMATCH", line)
    return lines


# ---- a C program that prints every intermediate integer of the header ---------------------------

INTERNALS_C = r"""
#include <stdio.h>
#include "{header}"
int main(void)
{{
    float obs[{P}_OBS_DIM], act[{P}_ACT_DIM];
    int8_t x[{P}_P_L0_ROW], h0[{P}_P_L1_ROW], h1[{P}_P_L2_ROW];
    uint32_t scratch[{P}_P_SCRATCH_WORDS];
    const {p}_p_params *prm = &{p}_p_tasks[0];
    size_t k;
    while (fread(obs, sizeof obs, 1, stdin) == 1) {{
        for (k = 0; k < {P}_P_L0_ROW; ++k) x[k] = 0;
        for (k = 0; k < {P}_P_L1_ROW; ++k) h0[k] = 0;
        for (k = 0; k < {P}_P_L2_ROW; ++k) h1[k] = 0;
        {p}_p_quantize_input_s8(obs, {p}_p_obs_mean, prm->in_mul, {P}_OBS_DIM, x);
        {p}_p_dense_relu_s8(x, {P}_P_L0_ROW, prm->w0, prm->b0, prm->m0, prm->s0, {P}_P_L0_OUT, scratch, h0);
        {p}_p_dense_relu_s8(h0, {P}_P_L1_ROW, prm->w1, prm->b1, prm->m1, prm->s1, {P}_P_L1_OUT, scratch, h1);
        {p}_p_dense_out_s8(h1, {P}_P_L2_ROW, prm->w2, prm->b2, prm->deq, {P}_ACT_DIM, scratch, act);
        fwrite(x, 1, {P}_OBS_DIM, stdout);
        fwrite(h0, 1, {P}_P_L0_OUT, stdout);
        fwrite(h1, 1, {P}_P_L1_OUT, stdout);
        fwrite(act, sizeof act, 1, stdout);
        {p}_act(obs, act); /* the public function must give the same bits */
        fwrite(act, sizeof act, 1, stdout);
    }}
    return 0;
}}
"""


def run_internals(tmp_path: Path, header: Path, obs: np.ndarray, defines: tuple[str, ...] = (),
                  cc: str = "gcc", opt: str = "-O2") -> dict[str, np.ndarray]:
    src = tmp_path / "internals.c"
    src.write_text(INTERNALS_C.format(header=header.name, P="TENET_POLICY", p="tenet_policy"))
    exe = tmp_path / f"internals{len(defines)}{cc}{opt}"
    proc = subprocess.run([cc, *STRICT, opt, *defines, f"-I{tmp_path}", str(src), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:3000]
    out = subprocess.run([str(exe)], input=np.ascontiguousarray(obs, np.float32).tobytes(), capture_output=True,
                         check=True).stdout
    n = obs.shape[0]
    rec = np.dtype([("x", "i1", 39), ("h0", "i1", 256), ("h1", "i1", 128), ("act", "<f4", 4), ("pub", "<f4", 4)])
    arr = np.frombuffer(out, dtype=rec, count=n)
    return {k: arr[k] for k in rec.names}


def write_header(tmp_path: Path, q, name: str = "tenet_policy") -> Path:
    path = tmp_path / f"{name}.h"
    path.write_text(emit_c.render_header(q, name=name, filename=path.name, command="pytest", precision="int8"))
    return path


def check_all_bits(c: dict[str, np.ndarray], q, obs: np.ndarray, label: str) -> None:
    ref = q.forward(obs)
    lines = []
    lines += report(f"{label} x", c["x"].astype(np.int32), ref["x"][:, :39])
    lines += report(f"{label} h0", c["h0"].astype(np.int32), ref["h0"])
    lines += report(f"{label} h1", c["h1"].astype(np.int32), ref["h1"])
    lines += report(f"{label} act bits", c["act"].view(np.uint32), ref["act"].view(np.uint32))
    lines += report(f"{label} public act bits", c["pub"].view(np.uint32), ref["act"].view(np.uint32))
    assert not lines, f"{len(lines)} mismatches (first: {lines[:5]})"


def host_has_avx512_vnni() -> bool:
    """True if `gcc -march=native` here defines what the header's x86 SIMD path needs."""
    out = subprocess.run(["gcc", "-march=native", "-dM", "-E", "-x", "c", "/dev/null"], capture_output=True,
                         text=True).stdout
    return all(f"#define {m} 1" in out for m in ("__AVX512F__", "__AVX512BW__", "__AVX512VL__", "__AVX512VNNI__"))


def native_macros(*flags: str) -> set[str]:
    """The macros gcc predefines for `flags` (default -march=native) that name an ISA extension."""
    out = subprocess.run(["gcc", *(flags or ("-march=native",)), "-dM", "-E", "-x", "c", "/dev/null"],
                         capture_output=True, text=True).stdout
    return {line.split()[1] for line in out.splitlines() if line.startswith("#define __")}


def native_path() -> str:
    """The int8 path the header should pick at -march=native on this machine."""
    m = native_macros()
    if host_has_avx512_vnni():
        return "avx512"
    if "__AVX2__" in m:
        return "avx2"
    if "__aarch64__" in m:
        return "neon"
    return "portable"


@pytest.mark.parametrize("defines", [("-DTENET_POLICY_P_S8_NO_SIMD", "-DTENET_POLICY_P_S8_NO_HOST"),
                                     ("-DTENET_POLICY_P_S8_EMULATE_DSP",),
                                     ("-march=native",)], ids=["portable", "dsp-emulated", "native"])
def test_every_integer_matches_numpy(tmp_path, quantized, policy, defines):
    """Every path (portable loop, DSP loop on emulated instructions, and with -march=native the
    AVX-512 VNNI intrinsics where this CPU has them) against the numpy reference."""
    header = write_header(tmp_path, quantized)
    obs = np.concatenate([synthetic_obs(policy, 1500, 3), adversarial_obs(policy), recorded_obs()])
    check_all_bits(run_internals(tmp_path, header, obs, defines, opt="-O3"), quantized, obs, "+".join(defines))
    assert "TENET_POLICY_P_S8_DSP" in header.read_text()
    want = {"-DTENET_POLICY_P_S8_NO_SIMD": "portable", "-DTENET_POLICY_P_S8_EMULATE_DSP": "dsp",
            "-march=native": native_path()}[defines[0]]
    assert selected_path(tmp_path, header, defines) == want  # 64-bit host: never the slow loop by default
    if defines == ("-march=native",) and host_has_avx512_vnni():
        # the SIMD path really was compiled in: its intrinsics are in the object
        exe = tmp_path / "internals1gcc-O3"  # run_internals names it after its options
        dis = subprocess.run(["objdump", "-d", str(exe)], capture_output=True, text=True).stdout
        assert "vpdpbusd" in dis


def selected_path(tmp_path: Path, header: Path, flags: tuple[str, ...]) -> str:
    """Which kernel path gcc's preprocessor picks for the header with these flags."""
    src = tmp_path / "which.c"
    src.write_text(f'#include "{header.name}"\n')
    out = subprocess.run(["gcc", *STRICT, *flags, "-dM", "-E", f"-I{tmp_path}", str(src)], capture_output=True,
                         text=True, check=True).stdout
    on = {m for m in ("DSP", "AVX512", "AVX2", "NEON", "HOST") if f"#define TENET_POLICY_P_S8_{m} 0" not in out}
    return {frozenset({"DSP"}): "dsp", frozenset({"AVX512"}): "avx512", frozenset({"HOST"}): "host",
            frozenset({"AVX2"}): "avx2", frozenset({"NEON"}): "neon",
            frozenset(): "portable"}.get(frozenset(on), "+".join(sorted(on)))


def gcc_accepts(flag: str) -> bool:
    return subprocess.run(["gcc", flag, "-E", "-x", "c", "/dev/null"], capture_output=True).returncode == 0


@pytest.mark.parametrize("march", ["haswell", "x86-64"])
def test_host_loop_matches_numpy(tmp_path, quantized, policy, march):
    """The auto-vectorised host loop of 64-bit hosts without AVX-512 VNNI (AVX2 at -march=haswell,
    SSE2 at -march=x86-64, forced: not the default there), gcc and clang at -O3, against numpy."""
    if not gcc_accepts(f"-march={march}"):
        pytest.skip(f"gcc does not accept -march={march} (not an x86 host)")
    header = write_header(tmp_path, quantized)
    flags = (f"-march={march}", "-DTENET_POLICY_P_S8_NO_SIMD", *(("-DTENET_POLICY_P_S8_FORCE_HOST",) if march == "x86-64" else ()))
    assert selected_path(tmp_path, header, flags) == "host"
    obs = np.concatenate([synthetic_obs(policy, 1000, 9), adversarial_obs(policy, 300), recorded_obs()])
    for cc in ("gcc", "clang") if shutil.which("clang") else ("gcc",):
        check_all_bits(run_internals(tmp_path, header, obs, flags, cc=cc, opt="-O3"), quantized, obs, f"{cc} {march}")


AVX2_FLAGS = ("-mavx2", "-mfma", "-mno-avx512f")


@pytest.mark.parametrize("variant", ["avx2", "avx-vnni"])
def test_avx2_intrinsics_match_numpy(tmp_path, quantized, policy, variant):
    """The x86 AVX2 path of hosts without AVX-512 (vpmaddubsw + vpmaddwd; with -mavxvnni the
    256-bit vpdpbusd), gcc and clang at -O2 and -O3, against numpy on random, adversarial and
    real inputs. Built here with -mno-avx512f: __AVX512F__ must then be undefined, so even an
    AVX-512 machine runs the AVX2 code."""
    flags = (*AVX2_FLAGS, *(("-mavxvnni",) if variant == "avx-vnni" else ()))
    need = {"avx2": "avx2", "avx-vnni": "avx_vnni"}[variant]
    if not all(gcc_accepts(f) for f in flags):
        pytest.skip(f"gcc does not accept {' '.join(flags)} (not an x86 host)")
    if need not in host.cpu_features():
        pytest.skip(f"this CPU has no {need}: it cannot run the {variant} path")
    macros = native_macros(*flags)
    assert "__AVX2__" in macros and "__AVX512F__" not in macros
    assert ("__AVXVNNI__" in macros) == (variant == "avx-vnni")
    header = write_header(tmp_path, quantized)
    assert selected_path(tmp_path, header, flags) == "avx2"
    obs = np.concatenate([synthetic_obs(policy, 1000, 21), adversarial_obs(policy, 300), recorded_obs()])
    for cc in ("gcc", "clang") if shutil.which("clang") else ("gcc",):
        for opt in ("-O2", "-O3"):
            c = run_internals(tmp_path, header, obs, flags, cc=cc, opt=opt)
            check_all_bits(c, quantized, obs, f"{cc} {opt} {variant}")
    # no call to any function (clang turns variable-length byte copies into memcpy calls)
    (tmp_path / "ctl.c").write_text(f'#include "{header.name}"\nvoid ctl(const float *o, float *a);\n'
                                    "void ctl(const float *o, float *a) { tenet_policy_act(o, a); }\n")
    for cc in ("gcc", "clang") if shutil.which("clang") else ("gcc",):
        for opt in ("-O1", "-O2", "-O3", "-Os"):
            subprocess.run([cc, *STRICT, opt, *flags, "-c", "ctl.c", "-o", "ctl.o"], cwd=tmp_path, check=True)
            nm = subprocess.run(["nm", "-u", "ctl.o"], cwd=tmp_path, capture_output=True, text=True).stdout
            assert not nm.split(), f"{cc} {opt} {variant}: calls {nm.split()}"
    # the masked loads and stores of partial vectors never touch memory past the arrays
    san = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", *flags)
    check_all_bits(run_internals(tmp_path, header, obs[:400], san, opt="-O1"), quantized, obs[:400], f"asan {variant}")
    exe = tmp_path / f"internals{len(flags)}clang-O3" if shutil.which("clang") else tmp_path / f"internals{len(flags)}gcc-O3"
    dis = subprocess.run(["objdump", "-d", str(exe)], capture_output=True, text=True).stdout
    assert ("vpdpbusd" if variant == "avx-vnni" else "vpmaddubsw") in dis and "zmm" not in dis


def test_cffi_actions_match_numpy_bit_for_bit(tmp_path, quantized, policy):
    cpol = host.load_header(write_header(tmp_path, quantized))
    obs = np.concatenate([synthetic_obs(policy, 3000, 4), adversarial_obs(policy), recorded_obs()])
    got = cpol.batch(obs)
    want = quantized.act(obs)
    lines = report("act bits (batch)", got.view(np.uint32), want.view(np.uint32))
    one = np.stack([cpol(o) for o in obs[:200]])
    lines += report("act bits (single call)", one.view(np.uint32), want[:200].view(np.uint32))
    assert not lines, f"{len(lines)} mismatches"
    assert np.all(np.isfinite(got)) and np.abs(got).max() <= 1.0


def test_clang_and_O3_agree(tmp_path, quantized, policy):
    if not shutil.which("clang"):
        pytest.skip("clang is not installed (apt-get install -y clang)")
    header = write_header(tmp_path, quantized)
    obs = np.concatenate([synthetic_obs(policy, 500, 5), adversarial_obs(policy, 200)])
    for cc, opt in (("clang", "-O3"), ("gcc", "-O3"), ("clang", "-O0")):
        check_all_bits(run_internals(tmp_path, header, obs, cc=cc, opt=opt), quantized, obs, f"{cc} {opt}")


def test_real_expert_calibration_and_inputs(tmp_path, ckpt):
    """The documented calibration source: expert states of the nearest training task, loaded
    (collected on first use, ~6 s) from the local dataset; C == numpy on those real states."""
    base = instantiate(ckpt, "reach the goal", embedding=unit(1))
    policy = dataclasses.replace(base, nearest=Nearest(task="reach-v3", text="reach the goal", cosine=1.0))
    obs, note = calibration.calibration_observations(policy)
    assert obs.shape[1] == 39 and obs.shape[0] > 50 and "reach-v3" in note
    assert f"{quantize.CALIBRATION_EPISODES} expert episodes" in note
    again, _ = calibration.calibration_observations(policy)
    np.testing.assert_array_equal(obs, again)  # deterministic
    q = calibration.quantize_policy(policy)
    assert q.calibration == note
    header = write_header(tmp_path, q)
    assert "reach-v3" in header.read_text().split("*/", 1)[0]
    cpol = host.load_header(header)
    real = np.concatenate([obs, recorded_obs()])
    got, want = cpol.batch(real), q.act(real)
    assert not report("real act bits", got.view(np.uint32), want.view(np.uint32))
    # on the states it was calibrated on, int8 follows the float policy closely
    delta = np.abs(got - policy.reference_act(real))
    print(f"int8 vs f32 on {len(real)} real states: max |da| {delta.max():.4f}, mean {delta.mean():.5f}")
    assert delta.max() < 0.1


def test_calibration_data_cannot_be_obtained(policy):
    from tenet.errors import TenetError

    with pytest.raises(TenetError, match="calibration data cannot be obtained: .*task-0"):
        calibration.calibration_observations(policy)
    with pytest.raises(TenetError, match="calibration data cannot be obtained: expected observations"):
        quantize.quantize(policy, np.zeros((5, 7), np.float32))


def test_requantisation_constants(quantized):
    for layer in quantized.layers:
        acc_bound = np.abs(layer.b.astype(np.int64)) + 127 * np.abs(layer.w.astype(np.int64)).sum(axis=1)
        assert acc_bound.max() < 2**31  # no input can overflow the int32 accumulator
        assert np.all(layer.w[:, layer.n_in:] == 0) and layer.row % 4 == 0
        if layer.relu:
            assert np.all((layer.shift >= 1) & (layer.shift <= 62))
            assert np.all((layer.mult >= 2**30) & (layer.mult < 2**31))
            real = layer.in_scale * layer.w_scale / layer.out_scale
            approx = layer.mult.astype(np.float64) * 2.0 ** -layer.shift.astype(np.float64)
            assert np.max(np.abs(approx / real - 1)) < 2**-30
    for m in (1e-12, 3e-5, 0.7, 1.0, 1.9999999999, 12345.0):
        mult, shift = quantize.multiplier_shift(m)
        assert 1 <= shift <= 62 and 0 < mult < 2**31
        assert abs(mult * 2.0**-shift / m - 1) < 2**-29 or m < 2**-32


def _float_error(q, policy, obs: np.ndarray) -> float:
    return float(np.abs(q.act(obs) - policy.reference_act(obs)).mean())


def test_gptq_and_bias_correction_beat_plain_rounding(policy, monkeypatch):
    """Error-feedback rounding plus bias correction must be closer to the float policy than
    nearest rounding, on held-out states (not the calibration ones), while every weight stays a
    per-channel int8 with the plain-rounding scale and within one step of the plain rounding's
    neighbourhood of the weight (|q - W / s| <= a few steps)."""
    def states(n: int, seed: int) -> np.ndarray:  # correlated entries, as real states are (6-d latent)
        rng = np.random.default_rng(seed)
        mix = np.random.default_rng(0).normal(size=(6, policy.spec.obs_dim))
        return (policy.obs_mean + policy.obs_std * (rng.normal(size=(n, 6)) @ mix)).astype(np.float32)

    calib, held = states(400, 1), states(800, 21)
    smart = quantize.quantize(policy, calib, "test")
    monkeypatch.setattr(quantize, "WEIGHT_ROUNDING", "nearest")
    monkeypatch.setattr(quantize, "BIAS_CORRECTION", False)
    plain = quantize.quantize(policy, calib, "test")
    e_smart, e_plain = _float_error(smart, policy, held), _float_error(plain, policy, held)
    print(f"mean |a_int8 - a_f32| on held-out states: plain {e_plain:.5f}, gptq + bias correction {e_smart:.5f}")
    assert e_smart < e_plain
    for ls, lp in zip(smart.layers, plain.layers):
        np.testing.assert_array_equal(ls.w_scale, lp.w_scale)
        assert np.abs(ls.w.astype(int) - lp.w.astype(int)).max() <= 16  # a correction, not new weights
        assert np.abs(ls.w.astype(int)).max() <= 127


def test_gptq_round_cancels_error_where_the_data_are():
    """Layer-level: on held-out inputs from the calibration's distribution (correlated entries),
    the output error of error-feedback rounding is well below nearest rounding's."""
    rng = np.random.default_rng(5)
    mix = rng.normal(size=(8, 40))
    x_cal, x_new = rng.normal(size=(500, 8)) @ mix, rng.normal(size=(500, 8)) @ mix
    w = rng.normal(size=(64, 40))
    s_w = np.abs(w).max(axis=1) / 127
    q_gptq = quantize._gptq_round(w, s_w, x_cal, quantize.GPTQ_DAMP)
    q_near = np.clip(np.rint(w / s_w[:, None]), -127, 127)
    err = lambda q: np.linalg.norm(x_new @ (w - q * s_w[:, None]).T)
    print(f"output error on held-out inputs: nearest {err(q_near):.4f}, gptq {err(q_gptq):.4f}")
    assert err(q_gptq) < 0.7 * err(q_near)
    assert np.all(q_gptq == np.rint(q_gptq)) and np.abs(q_gptq).max() <= 127


def test_input_steps_per_entry(policy):
    """One input step per observation entry: range = max(calibration max |normalised|, floor)."""
    obs = synthetic_obs(policy, 300, 2)
    obs[:, 3] = policy.obs_mean[3]  # a constant entry: the floor applies
    obs[:, 4] = policy.obs_mean[4] + 6 * policy.obs_std[4] * np.sign(np.arange(300) % 2 - 0.5)  # wide: +-6 std
    q = quantize.quantize(policy, obs, "test")
    h = np.abs((obs.astype(np.float64) - policy.obs_mean) / policy.obs_std).max(axis=0)
    want = np.maximum(h * quantize.INPUT_MARGIN, quantize.INPUT_FLOOR) / 127
    np.testing.assert_allclose(q.in_scales, want, rtol=1e-12)
    assert q.in_scales[3] == quantize.INPUT_FLOOR / 127 and q.in_scales[4] > 5.9 / 127
    np.testing.assert_allclose(q.in_mul, (1 / (policy.obs_std.astype(np.float64) * want)).astype(np.float32))
    assert q.layers[0].in_scale == 1.0  # the steps live in the first layer's weights
    x = q.quantize_input(obs)
    assert np.abs(x[:, 4]).max() == 127 and np.all(x[:, 3] == 0)


def test_weight_budget_and_determinism(policy, quantized):
    assert quantize.weight_bytes(policy) == quantized.weight_bytes <= 50 * 1024
    a = emit_c.render_header(quantized, precision="int8", command="x")
    b = emit_c.render_header(quantize.quantize(policy, synthetic_obs(policy, 400, 1), "400 synthetic observations (test)"),
                             precision="int8", command="x")
    assert a == b
    head = a.split("*/", 1)[0]
    for text in ("Precision:     int8", "round half up", "Calibration:", "(int64(acc) * mult + 2^(shift-1)) >> shift",
                 "sha256 " + policy.checkpoint_sha256, "__ARM_FEATURE_DSP"):
        assert text in head or text in a, text
    assert "#include <stdio.h>" not in a and "math.h" not in a


@pytest.mark.parametrize("cc", ["gcc", "clang", "g++", "clang++"])
def test_header_compiles_strictly_no_heap_no_libm(tmp_path, quantized, cc):
    if not shutil.which(cc):
        pytest.skip(f"{cc} is not installed")
    header = write_header(tmp_path, quantized)
    cxx = cc.endswith("++")
    src = tmp_path / ("use.cpp" if cxx else "use.c")
    src.write_text(f'#include "{header.name}"\nvoid use(const float *o, float *a);\n'
                   "void use(const float *o, float *a) { tenet_policy_act(o, a); }\n")
    flags = ["-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror"] if cxx else STRICT
    obj = tmp_path / "use.o"
    proc = subprocess.run([cc, *flags, "-O2", "-c", str(src), "-o", str(obj)], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[:3000]
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True).stdout.split()
    assert not set(undefined) & {"malloc", "free", "calloc", "lrintf", "roundf", "floorf", "memcpy"}, undefined


def test_cortex_m_builds_use_smlad(tmp_path, quantized):
    if not shutil.which("arm-none-eabi-gcc"):
        pytest.skip("arm-none-eabi-gcc is not installed (apt-get install -y gcc-arm-none-eabi)")
    header = write_header(tmp_path, quantized)
    src = tmp_path / "m.c"
    src.write_text(f'#include "{header.name}"\nvoid use(const float *o, float *a);\n'
                   "void use(const float *o, float *a) { tenet_policy_act(o, a); }\n")
    for cpu, fpu, expect in (("cortex-m4", ["-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"], True),
                             ("cortex-m3", ["-mfloat-abi=soft"], False)):
        obj = tmp_path / f"{cpu}.o"
        proc = subprocess.run(["arm-none-eabi-gcc", *STRICT, "-O2", f"-mcpu={cpu}", "-mthumb", *fpu, "-c", str(src),
                               "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[:3000]
        dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True, text=True).stdout
        assert ("\tsmlad\t" in dis) == expect and ("\tsxtb16\t" in dis) == expect, cpu


def test_cli_int8_with_calibration_file(tmp_path, ckpt, policy):
    np.save(tmp_path / "cal.npy", synthetic_obs(policy, 300, 9))
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.cli", "reach the goal", "-o", "p8.h", "--precision",
                           "int8", "--calibration", "cal.npy", "--checkpoint", str(ckpt.path)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "int8" in proc.stdout and "47,164 weight bytes" in proc.stdout and "calibrated on 300" in proc.stdout
    text = (tmp_path / "p8.h").read_text()
    assert "Precision:     int8" in text and "300 caller-supplied observations" in text
    bad = subprocess.run([sys.executable, "-m", "tenet.codegen.cli", "reach", "-o", "p.h", "--calibration", "cal.npy",
                          "--checkpoint", str(ckpt.path)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--calibration is for --precision int8 only" in bad.stderr
