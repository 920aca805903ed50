"""The generated float32 header: contract of DESIGN.md §3.1, compiled for real.

Headers are rendered in-process from a small random checkpoint and a fixed unit embedding (no
text encoder needed); the CLI itself is exercised in test_export_cli.py.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import emit_c
from tenet.codegen.instantiate import instantiate
from _helpers import unit

STRICT_C = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
STRICT_CXX = ["-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
LIBM = {"sin", "cos", "tanh", "tanhf", "exp", "expf", "log", "logf", "sqrt", "sqrtf", "pow", "powf", "fabs", "fabsf"}
HEAP = {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign"}


@pytest.fixture(scope="module")
def policy(ckpt):
    return instantiate(ckpt, "pick the puck and place it", embedding=unit(0))


def write_header(dirpath: Path, policy, name: str = "tenet_policy") -> Path:
    path = dirpath / f"{name}.h"
    path.write_text(emit_c.render_header(policy, name=name, filename=path.name, command="pytest"), encoding="utf-8")
    return path


def compilers(kind: str = "c") -> list[str]:
    names = ("gcc", "clang") if kind == "c" else ("g++", "clang++")
    found = [c for c in names if shutil.which(c)]
    assert found or kind != "c", "no C compiler on this machine"
    return found


def compile_ok(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stderr[:4000]}"


USE_C = """#include "{header}"
#include <stdio.h>
int main(void)
{{
    float obs[{P}_OBS_DIM] = {{0}};
    float act[{P}_ACT_DIM];
    {p}_act(obs, act);
    printf("%g\\n", (double)act[0]);
    return {P}_PARAM_COUNT > 0 ? 0 : 1;
}}
"""


@pytest.mark.parametrize(("cc", "opt"), [("gcc", "-O0"), ("gcc", "-O3"), ("clang", "-O0"), ("clang", "-O3")])
def test_header_compiles_warning_free(tmp_path, policy, cc, opt):
    if not shutil.which(cc):
        pytest.skip(f"{cc} is not installed (apt-get install -y {cc})")
    header = write_header(tmp_path, policy)
    (tmp_path / "use.c").write_text(USE_C.format(header=header.name, P="TENET_POLICY", p="tenet_policy"))
    (tmp_path / "only_include.c").write_text(f'#include "{header.name}"\n#include "{header.name}"\nint dummy;\n')
    compile_ok([cc, *STRICT_C, opt, "use.c", "-o", "use"], tmp_path)
    compile_ok([cc, *STRICT_C, opt, "-c", "only_include.c", "-o", "only.o"], tmp_path)
    assert subprocess.run(["./use"], cwd=tmp_path).returncode == 0


def test_header_compiles_as_cxx(tmp_path, policy):
    cxx = compilers("c++")
    if not cxx:
        pytest.skip("no C++ compiler installed")
    header = write_header(tmp_path, policy)
    (tmp_path / "use.cpp").write_text(USE_C.format(header=header.name, P="TENET_POLICY", p="tenet_policy"))
    for c in cxx:
        compile_ok([c, *STRICT_CXX, "-O2", "use.cpp", "-o", f"use_{c}"], tmp_path)


@pytest.mark.parametrize("opt", ["-O0", "-O3"])
def test_object_needs_no_heap_no_libm(tmp_path, policy, opt):
    """nm: an object that calls the policy references no external symbol at all."""
    header = write_header(tmp_path, policy)
    (tmp_path / "ctl.c").write_text(
        f'#include "{header.name}"\nvoid control_step(const float *o, float *a) {{ tenet_policy_act(o, a); }}\n'
    )
    compile_ok(["gcc", *STRICT_C, opt, "-c", "ctl.c", "-o", "ctl.o"], tmp_path)
    out = subprocess.run(["nm", "ctl.o"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    undefined = {line.split()[-1] for line in out.splitlines() if line.split()[-2:-1] == ["U"]}
    assert not undefined & (LIBM | HEAP), undefined
    assert undefined == set(), f"unexpected external symbols: {sorted(undefined)}"
    # weights are read-only data (flash on an MCU), and there is no writable data at all
    kinds = {line.split()[-2] for line in out.splitlines() if len(line.split()) == 3}
    assert not kinds & {"D", "d", "B", "b"}, out


def test_two_prefixes_in_one_translation_unit(tmp_path, ckpt):
    a = instantiate(ckpt, "reach the goal", embedding=unit(1))
    b = instantiate(ckpt, "open the door", embedding=unit(2))
    ha, hb = write_header(tmp_path, a, "reach"), write_header(tmp_path, b, "door_open")
    (tmp_path / "both.c").write_text(
        f'#include "{ha.name}"\n#include "{hb.name}"\n#include <stdio.h>\n'
        "int main(void) {\n"
        "    float obs[REACH_OBS_DIM] = {0}, a1[REACH_ACT_DIM], a2[DOOR_OPEN_ACT_DIM];\n"
        "    int k, differ = 0;\n"
        "    reach_act(obs, a1); door_open_act(obs, a2);\n"
        "    for (k = 0; k < REACH_ACT_DIM; ++k) differ |= a1[k] != a2[k];\n"
        "    printf(\"%d\\n\", differ); return differ ? 0 : 1;\n}\n"
    )
    for cc in compilers("c"):
        compile_ok([cc, *STRICT_C, "-O2", "both.c", "-o", f"both_{cc}"], tmp_path)
        assert subprocess.run([f"./both_{cc}"], cwd=tmp_path).returncode == 0


def test_header_contract_text(policy):
    text = emit_c.render_header(policy, name="tenet_policy", filename="policy.h", command="tenet-export x -o policy.h")
    includes = re.findall(r"^\s*#\s*include\s*(\S+)", text, re.M)
    assert sorted(set(includes)) == ["<stddef.h>", "<stdint.h>"]
    for needle in (
        "#define TENET_POLICY_OBS_DIM 39",
        "#define TENET_POLICY_ACT_DIM 4",
        f"#define TENET_POLICY_PARAM_COUNT {policy.param_count}",
        "static inline void tenet_policy_act(const float *obs, float *act)",
        policy.checkpoint_sha256,
        '"pick the puck and place it"',
        "Command:       tenet-export x -o policy.h",
        "Suite:         mt10",
        "Encoder:       minilm",
        "Precision:     float32",
        "39 -> 256 relu -> 128 relu -> 4",
        f"generator {emit_c.GENERATOR_VERSION}",
    ):
        assert needle in text, needle
    assert "malloc(" not in text and "math.h" not in text
    # every array is static const; no other file-scope storage (no mutable globals)
    assert not re.search(r"^static (?!const|inline)", text, re.M)
    assert not re.search(r"^(?!static|#|typedef| |\t|/|\*|\}|$)\w", text, re.M)
    # every private symbol carries the prefix: no bare tenet_ kernel names leak
    assert not re.search(r"\btenet_(?!policy|f32\.h)", text)
    assert not re.search(r"\d{4}-\d{2}-\d{2}", text), "no dates/timestamps in generated code"


def test_render_is_deterministic(policy):
    a = emit_c.render_header(policy, name="p", filename="p.h", command="c")
    b = emit_c.render_header(policy, name="p", filename="p.h", command="c")
    assert a == b


def test_sentence_cannot_break_the_comment(ckpt, tmp_path):
    nasty = instantiate(ckpt, "push */ the #include <stdio.h> block\n*/ int x;", embedding=unit(3))
    header = write_header(tmp_path, nasty)
    (tmp_path / "t.c").write_text(f'#include "{header.name}"\n')
    compile_ok(["gcc", *STRICT_C, "-c", "t.c", "-o", "t.o"], tmp_path)


DUMP_C = """#include <string.h>
#include "{header}"
static size_t put(float *out, size_t at, const float *src, size_t n) {{ memcpy(out + at, src, n * sizeof *src); return at + n; }}
__attribute__((visibility("default"))) size_t dump(float *out)
{{
    size_t at = 0;
    at = put(out, at, tenet_policy_p_obs_mean, TENET_POLICY_OBS_DIM);
    at = put(out, at, tenet_policy_p_obs_std, TENET_POLICY_OBS_DIM);
{layers}
    return at;
}}
"""


def test_literals_are_the_exact_float32_values(tmp_path, policy):
    """Every constant in the header has the very bits of the numpy arrays (input-major W)."""
    import cffi

    header = write_header(tmp_path, policy)
    layer_lines = []
    for k, (w, b) in enumerate(policy.layers):
        layer_lines.append(f"    at = put(out, at, tenet_policy_p_w{k}, {w.size});")
        layer_lines.append(f"    at = put(out, at, tenet_policy_p_b{k}, {b.size});")
    (tmp_path / "dump.c").write_text(DUMP_C.format(header=header.name, layers="\n".join(layer_lines)))
    compile_ok(["gcc", "-std=c99", "-O1", "-shared", "-fPIC", "dump.c", "-o", "libdump.so"], tmp_path)
    expected = [policy.obs_mean, policy.obs_std]
    for w, b in policy.layers:
        expected += [np.ascontiguousarray(w.T), b]
    expected = np.concatenate([np.asarray(e, np.float32).reshape(-1) for e in expected])
    ffi = cffi.FFI()
    ffi.cdef("size_t dump(float *out);")
    lib = ffi.dlopen(str(tmp_path / "libdump.so"))
    got = np.zeros_like(expected)
    n = lib.dump(ffi.cast("float *", got.ctypes.data))
    assert n == expected.size
    bad = np.flatnonzero(got.view(np.uint32) != expected.view(np.uint32))
    assert bad.size == 0, f"{bad.size} literals differ, first at {bad[:5]}: {got[bad[:5]]} vs {expected[bad[:5]]}"


@pytest.mark.parametrize("name", ["", "1abc", "a-b", "int", "foo__bar", "_x", "x_", "a b", "é"])
def test_bad_names_are_rejected(name):
    from tenet.errors import TenetError

    with pytest.raises(TenetError):
        emit_c.check_name(name)


@pytest.mark.parametrize("name", ["tenet_policy", "reach", "Reach2", "a_b_c"])
def test_good_names_are_accepted(name):
    assert emit_c.check_name(name) == name


def test_c_float_round_trips():
    vals = np.array([0.0, -0.0, 1.0, -1.0, 1e-45, 3.4028235e38, 0.1, 1 / 3, 12345.678, 1e-20], np.float32)
    for v in vals:
        lit = emit_c.c_float(v)
        assert lit.endswith("f") and ("." in lit or "e" in lit)
        assert np.float32(float(lit[:-1])).view(np.uint32) == v.view(np.uint32), (v, lit)
