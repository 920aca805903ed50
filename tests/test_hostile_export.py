"""Issue #17 on the export side: what a user types or a checkpoint contains cannot destroy a file,
reach the terminal or the header raw, or end in a traceback; a header keeps its float contract,
its names and its no-call promise whatever the compiler's flags.

CLI cases run the real entry point (`python -m tenet.codegen.cli`): an error is exit code 2, one
line on stderr, no traceback and no file (partial or temporary) left behind.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import stat
import subprocess
import sys
import unicodedata
from pathlib import Path

import numpy as np
import pytest

from tenet.codegen import emit_c, host, quantize
from tenet.codegen.emulate_f32 import exact_f32_act
from tenet.codegen.instantiate import instantiate
from tenet.errors import TenetError
from _helpers import unit

EXPORT = [sys.executable, "-m", "tenet.codegen.cli"]
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
HOSTILE_TEXT = "open \x1b[31mthe\x1b[0m drawer \u202eevil\u202c \u2066x\u2069 \u200f\u200e\x07\x85 \u2028end"


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory) -> Path:
    from tenet.checkpoint import random_checkpoint

    return random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.safetensors", suite="mt10")


@pytest.fixture(scope="module")
def hostile_ckpt_path(tmp_path_factory) -> Path:
    """A valid checkpoint whose training texts and task names carry terminal escape codes and bidi
    controls (every text, so whichever is nearest is hostile)."""
    import torch

    from tenet.checkpoint import save_checkpoint
    from tenet.hypernet import HyperConfig, TeNet
    from tenet.policy import PolicySpec

    torch.manual_seed(0)
    model = TeNet(PolicySpec(obs_dim=39, act_dim=4), HyperConfig(embed_dim=384, cond_dim=64))
    model.round_head_to_storage()
    texts = [f"{HOSTILE_TEXT} {i}" for i in range(4)]
    emb = torch.nn.functional.normalize(torch.randn(4, 384, generator=torch.Generator().manual_seed(0)), dim=-1)
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("hostile") / "hostile.safetensors"
    save_checkpoint(path, model, suite="mt10", encoder="minilm", pooling="mean",
                    obs_mean=rng.normal(size=39).astype(np.float32),
                    obs_std=rng.uniform(0.5, 2.0, size=39).astype(np.float32),
                    train_texts=texts, train_text_tasks=[f"task\x1b]0;owned\x07-{i}\u202e" for i in range(4)],
                    train_embeddings=emb.numpy(), command="hostile test checkpoint")
    return path


def run(args: list, cwd: Path, umask: int | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    """The real entry point; arguments may be bytes (undecodable on purpose)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    argv = [a if isinstance(a, bytes) else os.fsencode(str(a)) for a in [*EXPORT, *args]]
    return subprocess.run(argv, cwd=cwd, capture_output=True, env=env, timeout=timeout,
                          preexec_fn=None if umask is None else (lambda: os.umask(umask)))


def err_lines(proc) -> list[str]:
    text = proc.stderr.decode("utf-8", "replace")
    # transformers may draw a progress bar on stderr while loading; it is not our message
    return [l for l in text.splitlines() if l.strip() and "Loading weights" not in l]


def one_line_error(proc, needle: str) -> str:
    lines = err_lines(proc)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert b"Traceback" not in proc.stderr, proc.stderr.decode(errors="replace")
    assert len(lines) == 1 and lines[0].startswith("tenet-export: error: ") and needle in lines[0], lines
    return lines[0]


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def unsafe_chars(text: str) -> set[str]:
    """Characters a terminal or -Wbidi-chars must never see raw (newlines aside)."""
    return {ch for ch in text if ch not in "\n" and unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Zl", "Zp")}


# ---- 1. -o never destroys what is not a regular file ----------------------------------------

def test_fifo_output_is_refused_and_left_a_fifo(tmp_path, ckpt_path):
    fifo = tmp_path / "f.h"
    os.mkfifo(fifo)
    proc = run(["open the drawer", "-o", "f.h", "--checkpoint", ckpt_path], tmp_path, timeout=60)
    one_line_error(proc, "not a regular file")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert listing(tmp_path) == ["f.h"]


def test_trailing_separator_output_is_refused(tmp_path, ckpt_path):
    proc = run(["open the drawer", "-o", "x.h/", "--checkpoint", ckpt_path], tmp_path, timeout=60)
    one_line_error(proc, "directory")
    assert listing(tmp_path) == []


def test_symlink_output_is_replaced_not_written_through_and_follows_the_umask(tmp_path, ckpt_path):
    target = tmp_path / "target.h"
    target.write_text("not yours\n")
    target.chmod(0o600)
    (tmp_path / "link.h").symlink_to("target.h")
    proc = run(["open the drawer", "-o", "link.h", "--checkpoint", ckpt_path, "-q"], tmp_path, umask=0o027)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")
    link = tmp_path / "link.h"
    assert not link.is_symlink() and stat.S_ISREG(os.lstat(link).st_mode)
    assert "tenet_policy_act" in link.read_text()
    assert target.read_text() == "not yours\n" and stat.S_IMODE(target.stat().st_mode) == 0o600
    assert stat.S_IMODE(link.stat().st_mode) == 0o640  # 0666 & ~umask, not the old target's mode
    assert listing(tmp_path) == ["link.h", "target.h"]  # no temporary left


# ---- 4. arguments that are not UTF-8 fail before anything is loaded --------------------------

def test_non_utf8_sentence_fails_at_the_argument_stage(tmp_path):
    # a checkpoint that does not exist: the UTF-8 check must come first, before any loading
    proc = run([b"\xff\xfe", "-o", "x.h", "--checkpoint", tmp_path / "absent.safetensors"], tmp_path, timeout=60)
    line = one_line_error(proc, "not valid UTF-8")
    assert "\\xff\\xfe" in line
    assert listing(tmp_path) == []


def test_non_utf8_output_path_fails_at_the_argument_stage(tmp_path):
    proc = run(["open the drawer", "-o", b"\xff\xfe.h", "--checkpoint", tmp_path / "absent.safetensors"], tmp_path,
               timeout=60)
    one_line_error(proc, "not valid UTF-8")
    assert os.listdir(os.fsencode(tmp_path)) == []


# ---- 5. control and bidi characters are escaped in the header and on the terminal ------------

def test_control_and_bidi_characters_never_reach_the_header_or_terminal_raw(tmp_path, hostile_ckpt_path):
    proc = run([HOSTILE_TEXT, "-o", "h.h", "--checkpoint", hostile_ckpt_path], tmp_path)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")
    out, err = proc.stdout.decode("utf-8"), proc.stderr.decode("utf-8")
    assert "nearest" in out and "\\u202e" in out and "\\x1b" in out  # shown, escaped
    assert not unsafe_chars(out) and not unsafe_chars(err), (unsafe_chars(out), unsafe_chars(err))
    text = (tmp_path / "h.h").read_text(encoding="utf-8")
    assert not unsafe_chars(text), unsafe_chars(text)
    assert "\\u202eevil" in text and "\\x1b]0;owned\\x07" in text  # the sentence and the checkpoint's texts
    (tmp_path / "use.c").write_text('#include "h.h"\nvoid ctl(const float *o, float *a) { tenet_policy_act(o, a); }\n')
    for cc in ("gcc", "clang"):
        if not shutil.which(cc):
            continue
        extra = ["-Wbidi-chars=any"] if _accepts(cc, "-Wbidi-chars=any") else []  # gcc 12 and later
        proc = subprocess.run([cc, *STRICT, *extra, "-c", "use.c", "-o", f"use_{cc}.o"], cwd=tmp_path,
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[:3000]


def test_comment_text_and_bank_strings_survive_any_text(ckpt, tmp_path):
    """In-process, harder than the CLI allows: trigraphs, comment ends, every kind of control."""
    nasty = "a??/ */ /* \t\x1b\u202e\u2066\ufeff\udcff z ??/"
    assert not unsafe_chars(emit_c.comment_text(nasty))
    assert "*/" not in emit_c.comment_text(nasty) and "??/" not in emit_c.comment_text(nasty)
    policies = [instantiate(ckpt, s, embedding=unit(40 + k)) for k, s in enumerate([nasty, "close the drawer"])]
    (tmp_path / "bank.h").write_text(emit_c.render_bank(policies, name="bank", filename="bank.h"), encoding="utf-8")
    assert not unsafe_chars((tmp_path / "bank.h").read_text(encoding="utf-8"))
    (tmp_path / "t.c").write_text('#include "bank.h"\n#include <stdio.h>\n'
                                  'int main(void) { fputs(bank_task_sentences[0], stdout); return 0; }\n')
    flags = ["-Wbidi-chars=any"] if _accepts("gcc", "-Wbidi-chars=any") else []
    proc = subprocess.run(["gcc", *STRICT, *flags, "t.c", "-o", "t"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:3000]
    got = subprocess.run([str(tmp_path / "t")], capture_output=True, check=True).stdout
    assert got == " ".join(nasty.split()).encode("utf-8", "surrogateescape")  # the table keeps the very bytes


# ---- 6. int8 calibration says what it does, with a progress bar ------------------------------

def test_int8_calibration_announces_the_collection_and_shows_progress(ckpt, monkeypatch, capsys, tmp_path):
    from tenet.codegen import calibration
    from tenet.codegen.sentence import Nearest

    policy = instantiate(ckpt, "reach the goal", embedding=unit(5))
    policy = dataclasses.replace(policy, nearest=Nearest(task="reach-v3", text="reach the goal", cosine=0.9))
    calls = []

    class Demos:
        obs = np.zeros((7, 39), np.float32)

    def fake_load_demos(suite, episodes_per_task, tasks, seed, progress):
        calls.append((tasks, episodes_per_task, progress))
        return Demos()

    monkeypatch.setattr(calibration, "load_demos", fake_load_demos)
    monkeypatch.setattr(calibration, "dataset_path", lambda did: tmp_path / "absent")
    calibration._expert_states.cache_clear()
    obs, note = calibration.calibration_observations(policy, progress=True)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "collecting 10 expert episodes of reach-v3" in err[0] and "--calibration" in err[0], err
    assert calls == [(["reach-v3"], quantize.CALIBRATION_EPISODES, True)]  # the tqdm bar of load_demos
    assert obs.shape == (7, 39) and "7 states" in note
    # quiet (tenet-export -q), or the dataset already cached: no line, no bar
    calibration._expert_states.cache_clear()
    calibration.calibration_observations(policy, progress=False)
    (tmp_path / "cached").mkdir()
    monkeypatch.setattr(calibration, "dataset_path", lambda did: tmp_path / "cached")
    calibration._expert_states.cache_clear()
    calibration.calibration_observations(policy, progress=True)
    assert capsys.readouterr().err == "" and [c[2] for c in calls[1:]] == [False, False]
    calibration._expert_states.cache_clear()


# ---- 9. the header keeps its float contract without -ffp-contract=off ------------------------

@pytest.fixture(scope="module")
def policy(ckpt):
    return instantiate(ckpt, "pick the puck and place it", embedding=unit(0))


DRIVE_C = r"""
#include <stdio.h>
#include "{header}"
int main(void)
{{
    float obs[{P}_OBS_DIM], act[{P}_ACT_DIM];
    while (fread(obs, sizeof obs, 1, stdin) == 1) {{
{call}
    }}
    return 0;
}}
"""


def drive(tmp_path: Path, header: Path, cmd: list[str], obs: np.ndarray, bank_tasks: int = 0,
          prefix: str = "tenet_policy") -> np.ndarray:
    """Compile a driver for `header` with `cmd` (compiler and flags) and run it on `obs`."""
    if bank_tasks:
        call = (f"        size_t t;\n        for (t = 0; t <= {bank_tasks}; ++t) {{\n"
                f"            {prefix}_act_task(t, obs, act); fwrite(act, sizeof act, 1, stdout);\n        }}")
    else:
        call = f"        {prefix}_act(obs, act); fwrite(act, sizeof act, 1, stdout);"
    src = tmp_path / "drive.c"
    src.write_text(DRIVE_C.format(header=header.name, P=prefix.upper(), call=call))
    exe = tmp_path / ("drive_" + re.sub(r"[^A-Za-z0-9]+", "_", " ".join(cmd)))
    proc = subprocess.run([*cmd, "-Wall", "-Wextra", "-Werror", f"-I{header.parent}", str(src), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:3000]
    out = subprocess.run([str(exe)], input=np.ascontiguousarray(obs, np.float32).tobytes(), capture_output=True,
                         check=True).stdout
    return np.frombuffer(out, np.float32).reshape(obs.shape[0], -1)


PLAIN_BUILDS = [["clang", "-O3", "-march=native"], ["gcc", "-O3", "-march=native", "-std=gnu11"],
                ["gcc", "-O2", "-march=native", "-ffp-contract=fast"]]


@pytest.fixture(scope="module")
def contract_case(policy):
    """100k random observations and the bit-exact reference's actions for them (computed once)."""
    rng = np.random.default_rng(9)
    obs = (policy.obs_mean + policy.obs_std * 3 * rng.standard_normal((100_000, 39))).astype(np.float32)
    return obs, exact_f32_act(policy, obs)


@pytest.mark.parametrize("cmd", PLAIN_BUILDS, ids=lambda c: " ".join(c))
def test_header_enforces_its_float_contract_without_the_flag(tmp_path, policy, contract_case, cmd):
    """Without -ffp-contract=off (clang's default contracts within expressions, gcc's GNU mode
    everywhere) FMA hardware fused x * w + acc: a third of 100k actions differed. The header's
    own pragmas must give the reference's bits."""
    if not shutil.which(cmd[0]):
        pytest.skip(f"{cmd[0]} is not installed")
    header = tmp_path / "p.h"
    header.write_text(emit_c.render_header(policy, filename=header.name, command="pytest"))
    obs, want = contract_case
    got = drive(tmp_path, header, cmd, obs)
    bad = np.flatnonzero((got.view(np.uint32) != want.view(np.uint32)).any(axis=1))
    assert bad.size == 0, f"{bad.size} of {len(obs)} actions differ, e.g. {got[bad[0]]} vs {want[bad[0]]}"


# ---- 10. include guards and private names --------------------------------------------------

def test_names_differing_only_in_case_get_their_own_guards(tmp_path, ckpt):
    a = instantiate(ckpt, "reach the goal", embedding=unit(1))
    b = instantiate(ckpt, "open the door", embedding=unit(2))
    (tmp_path / "lower.h").write_text(emit_c.render_header(a, name="reach", filename="lower.h"))
    (tmp_path / "upper.h").write_text(emit_c.render_header(b, name="REACH", filename="upper.h"))
    assert emit_c.include_guard("reach") != emit_c.include_guard("REACH") != emit_c.include_guard("Reach")
    src = ('#include "lower.h"\n#include "upper.h"\n#include <stdio.h>\n#include <string.h>\n'
           "int main(void) {\n    float obs[REACH_OBS_DIM] = {0}, x[REACH_ACT_DIM], y[REACH_ACT_DIM];\n"
           "    reach_act(obs, x); REACH_act(obs, y);\n"
           "    return memcmp(x, y, sizeof x) != 0 ? 0 : 1; /* two policies, both compiled in */\n}\n")
    build_and_run_everywhere(tmp_path, src, "both")


def build_and_run_everywhere(tmp_path: Path, src: str, stem: str) -> None:
    """`src` as C99 (gcc, clang) and C++11 (g++, clang++), warnings as errors (clang: and
    -Wreserved-identifier, under which C++ flags any name with `__`); each program exits 0."""
    ran = 0
    for cc in ("gcc", "clang", "g++", "clang++"):
        if not shutil.which(cc):
            continue
        cxx = cc.endswith("++")
        f = tmp_path / (f"{stem}.cpp" if cxx else f"{stem}.c")
        f.write_text(src)
        flags = ["-std=c++11", "-Wall", "-Wextra", "-Werror"] if cxx else list(STRICT)
        if cc.startswith("clang") and _accepts(cc, "-Wreserved-identifier"):
            flags.append("-Wreserved-identifier")
        proc = subprocess.run([cc, *flags, "-O1", f.name, "-o", f"{stem}_{cc}"], cwd=tmp_path, capture_output=True,
                              text=True)
        assert proc.returncode == 0, f"{cc}: {proc.stderr[:3000]}"
        assert subprocess.run([str(tmp_path / f"{stem}_{cc}")]).returncode == 0, cc
        ran += 1
    assert ran, "no C compiler on this machine"


def _code(text: str) -> str:
    """The header without comments and string literals."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)


PUBLIC = {"act", "act_task", "task_sentence", "task_sentences", "OBS_DIM", "ACT_DIM", "PARAM_COUNT", "TASK_COUNT"}


@pytest.fixture(scope="module")
def every_kind(ckpt):
    """(kind, name) -> header text, for the four kinds of header."""
    ps = [instantiate(ckpt, s, embedding=unit(20 + k)) for k, s in enumerate(["open the drawer", "close the drawer"])]
    qs = [quantize.quantize(p, _calib(p, k), "test") for k, p in enumerate(ps)]
    return {
        "f32": lambda name: emit_c.render_header(ps[0], name=name),
        "int8": lambda name: emit_c.render_header(qs[0], name=name, precision="int8"),
        "bank": lambda name: emit_c.render_bank(ps, name=name),
        "bank8": lambda name: emit_c.render_bank(qs, name=name, precision="int8"),
    }


def _calib(policy, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (policy.obs_mean + policy.obs_std * rng.normal(size=(300, 39))).astype(np.float32)


@pytest.mark.parametrize("kind", ["f32", "int8", "bank", "bank8"])
def test_private_names_have_no_double_underscore_and_cannot_meet_another_name(every_kind, kind):
    text = every_kind[kind]("reach")
    idents = set(re.findall(r"\b[A-Za-z_]\w*\b", _code(text)))
    # `__` only in the implementation's own names (__attribute__, __GNUC__, __m512i, ...)
    assert not {i for i in idents if "__" in i and not i.startswith("__")}
    ours = {i for i in idents if i.startswith(("reach_", "REACH_"))}
    defined = set(re.findall(r"^\s*#\s*define\s+(\w+)", text, re.M))
    assert defined <= ours | {i for i in defined if i.startswith("__")}, defined - ours
    for ident in ours:
        rest = ident[len("reach_"):]
        if rest in PUBLIC:
            continue
        # private: <name>_p_... / <NAME>_P_..., and never a public word or p_... after that
        assert ident.startswith(("reach_p_", "REACH_P_")), ident
        suffix = rest[2:]
        assert suffix not in PUBLIC and not suffix.lower().startswith("p_"), ident


def test_names_that_look_alike_share_one_translation_unit(tmp_path, every_kind):
    """`a` and `a_p` (whose public names begin like a's private ones), `a_p_t0` (like a's task
    arrays) and `A` (a's macros' own spelling), every kind of header, in C and C++."""
    names = {"f32": ["a", "a_p", "a_p_t0", "A"], "int8": ["i", "i_p"], "bank": ["b", "b_p"], "bank8": ["c", "c_p"]}
    lines, calls = [], []
    for kind, ns in names.items():
        for n in ns:
            (tmp_path / f"{n}_{kind}.h").write_text(every_kind[kind](n))
            lines.append(f'#include "{n}_{kind}.h"')
            calls.append(f"    {n}_act_task(1, obs, act);" if kind.startswith("bank") else f"    {n}_act(obs, act);")
    src = "\n".join(lines) + "\nint main(void)\n{\n    float obs[A_OBS_DIM] = {0}, act[A_ACT_DIM];\n" + \
          "\n".join(calls) + "\n    return act[0] >= -1.0f && act[0] <= 1.0f ? 0 : 1;\n}\n"
    build_and_run_everywhere(tmp_path, src, "tu")


def _accepts(cc: str, flag: str) -> bool:
    return subprocess.run([cc, flag, "-Werror", "-E", "-x", "c", os.devnull], capture_output=True).returncode == 0


# ---- 11. no call to any external function, whatever the build -------------------------------

NM_BUILDS = [  # (compiler, flags); {P} is the header's macro prefix
    ("clang", "-O3 -march=native"), ("gcc", "-O3 -march=native"),
    ("clang", "-O3 -march=haswell"), ("gcc", "-O3 -march=haswell"),  # the int8 AVX2 path
    ("clang", "-O3 -march=haswell -D{P}_P_S8_NO_SIMD"),  # the int8 host loop of AVX2 machines
    ("clang", "-Os"), ("clang", "-O2 -D{P}_P_F32_PORTABLE -D{P}_P_S8_NO_SIMD -D{P}_P_S8_NO_HOST"),
    ("gcc", "-O3 -D{P}_P_F32_PORTABLE -D{P}_P_S8_NO_SIMD -D{P}_P_S8_NO_HOST"),
    ("clang", "-Os -m32 -ffreestanding -fno-pic -D{P}_P_S8_FORCE_HOST"),
    ("arm-none-eabi-gcc", "-O2 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16"),
    ("arm-none-eabi-gcc", "-Os -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16"),
    ("arm-none-eabi-gcc", "-O3 -mcpu=cortex-m3 -mthumb"),  # no FPU: libgcc's soft-float helpers only
]


@pytest.mark.parametrize("kind", ["f32", "int8", "bank", "bank8"])
def test_objects_reference_no_external_function(tmp_path, every_kind, kind):
    """clang turned the int8 host loop's zero-fill into memset, and the portable float32 loop's
    bias copy into memcpy (arm-none-eabi-gcc -O2 too): symbols a no-libc image lacks."""
    (tmp_path / "p.h").write_text(every_kind[kind]("tenet_policy"))
    call = "tenet_policy_act_task(t, o, a)" if kind.startswith("bank") else "(void)t; tenet_policy_act(o, a)"
    (tmp_path / "ctl.c").write_text(f'#include "p.h"\nvoid ctl(size_t t, const float *o, float *a) {{ {call}; }}\n')
    ran = 0
    for cc, flags in NM_BUILDS:
        if not shutil.which(cc):
            continue
        cmd = [cc, *STRICT, *flags.format(P="TENET_POLICY").split(), "-c", "ctl.c", "-o", "ctl.o"]
        proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
        if proc.returncode != 0 and "-m32" in flags:
            continue  # no 32-bit support in this toolchain
        assert proc.returncode == 0, f"{' '.join(cmd)}: {proc.stderr[:2000]}"
        nm = "arm-none-eabi-nm" if cc.startswith("arm-") else "nm"
        out = subprocess.run([nm, "-u", "ctl.o"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
        undefined = [s.split()[-1] for s in out.splitlines() if s.strip()]
        if "-mfloat-abi=hard" not in flags and cc.startswith("arm-"):
            undefined = [s for s in undefined if not s.startswith("__aeabi_")]
        assert undefined == [], f"{' '.join(cmd)} references {undefined}"
        ran += 1
    assert ran >= 2


# ---- 12. bank sentences in other case, tenet-bench without a command, the library cache -------

def test_bank_sentences_differing_only_in_case_are_refused(tmp_path, ckpt_path, ckpt):
    proc = run(["open the drawer", "Open the  Drawer", "-o", "b.h", "--checkpoint", ckpt_path], tmp_path, timeout=60)
    one_line_error(proc, "differ only in letter case")
    assert listing(tmp_path) == []
    a, b = (instantiate(ckpt, s, embedding=unit(3)) for s in ("close the door", "CLOSE THE DOOR"))
    with pytest.raises(TenetError, match="differ only in letter case"):
        emit_c.render_bank([a, b])


def test_library_cache_keys_on_the_cpu_not_the_flag(tmp_path, policy, monkeypatch):
    assert str(host.cache_dir()).startswith(str(tmp_path.parent))  # the isolated test cache (conftest)
    header = tmp_path / "p.h"
    header.write_text(emit_c.render_header(policy, filename=header.name))
    host.target_signature.cache_clear()
    first = host.build(header)
    assert host.build(header) == first  # cached
    with monkeypatch.context() as m:
        m.setattr(host, "cpu_identity", lambda: "model name=another CPU; flags=avx avx2")
        host.target_signature.cache_clear()
        other = host.build(header)
        assert other != first and other.exists()  # the same flags on another CPU: another library
    host.target_signature.cache_clear()
    assert host.build(header) == first
    # what the flags enable is part of the key, here or anywhere: AVX2 and AVX-512 builds differ
    cc = host.compiler()
    if _accepts(cc, "-march=x86-64-v4"):
        assert host.target_signature(cc, ("-march=x86-64-v3",)) != host.target_signature(cc, ("-march=x86-64-v4",))
    host.target_signature.cache_clear()


@pytest.mark.parametrize("make, message", [
    (lambda d: "/dev/null", "is not a regular .npy file"),
    (lambda d: str(d), "is not a regular .npy file"),
    (lambda d: (np.savez(d / "c.npz", a=np.zeros((3, 39))), str(d / "c.npz"))[1], "not an .npz archive"),
    (lambda d: ((d / "empty.npy").write_bytes(b""), str(d / "empty.npy"))[1], "cannot read calibration"),
])
def test_calibration_files_that_are_not_arrays_are_one_line(tmp_path, make, message):
    path = make(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "tenet.codegen.cli", "pick the puck", "--precision", "int8",
                           "--calibration", path, "-o", str(tmp_path / "x.h")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.h").exists()
