"""Compile a generated header on the host and call it from Python through cffi.

`load_header(path)` builds runtime_c/harness/policy_shlib.c around the header into a shared
library (gcc -O3 -march=native -ffp-contract=off, cached under $TENET_CACHE/cpolicy by the hash of
header + harness + flags + what those flags target on this machine: `target_signature`) and
returns a `CPolicy`, whose `__call__` copies the observation into a
buffer whose pointer was cast once (DESIGN §4: converting numpy buffers per call costs ~1 µs), by
one casting assignment rather than np.asarray + np.copyto (another ~0.4 µs per call).

`compile_policy(policy)` renders, compiles and loads in one call; `tenet.codegen.parity` builds
the C backend of `tenet-eval` on it.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
import tempfile
from functools import lru_cache
from importlib import resources
from pathlib import Path

import cffi
import numpy as np

from tenet.codegen.emit_c import render_header
from tenet.errors import TenetError
from tenet.paths import cache_dir

HOST_FLAGS = ("-std=c99", "-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math")
WARN_FLAGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror")
_ACT_RE = re.compile(r"^static inline void ([A-Za-z][A-Za-z0-9_]*)_act\(const float \*obs, float \*act\)", re.M)
_ACT_TASK_RE = re.compile(
    r"^static inline void ([A-Za-z][A-Za-z0-9_]*)_act_task\(size_t task, const float \*obs, float \*act\)", re.M)

_CDEF = """
void tenet_harness_act(const float *obs, float *act);
void tenet_harness_act_batch(const float *obs, float *act, size_t n);
int tenet_harness_obs_dim(void);
int tenet_harness_act_dim(void);
long tenet_harness_param_count(void);
void tenet_harness_act_task(size_t task, const float *obs, float *act);
int tenet_harness_task_count(void);
"""


def compiler() -> str:
    """$CC or gcc/cc/clang from PATH; a clear error when the machine has no C compiler."""
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    raise TenetError("no C compiler found (install gcc, or set CC)")


def harness_dir() -> Path:
    return Path(str(resources.files("tenet.codegen.runtime_c") / "harness"))


def header_kind(header_text: str) -> tuple[str, bool]:
    """(the --name a header was generated with, whether it is a policy bank), from its public function."""
    match = _ACT_RE.search(header_text)
    if match is not None:
        return match.group(1), False
    match = _ACT_TASK_RE.search(header_text)
    if match is not None:
        return match.group(1), True
    raise TenetError("not a tenet-export header (no `static inline void <name>_act(...)` found)")


def header_prefix(header_text: str) -> str:
    """The --name a header was generated with, read from its one public function."""
    return header_kind(header_text)[0]


def harness_config(header: Path, prefix: str, bank: bool = False) -> str:
    """tenet_harness_config.h: binds a header's public names to the harness' fixed names
    (a bank's task 0 stands for the plain `act`)."""
    up = prefix.upper()
    act = f"#define TENET_HARNESS_ACT {prefix}_act\n"
    if bank:
        act = (f"#define TENET_HARNESS_ACT(obs, act) {prefix}_act_task(0, (obs), (act))\n"
               f"#define TENET_HARNESS_ACT_TASK {prefix}_act_task\n"
               f"#define TENET_HARNESS_TASK_COUNT {up}_TASK_COUNT\n")
    return (
        f'#include "{header.resolve()}"\n'
        + act
        + f"#define TENET_HARNESS_OBS_DIM {up}_OBS_DIM\n"
        f"#define TENET_HARNESS_ACT_DIM {up}_ACT_DIM\n"
        f"#define TENET_HARNESS_PARAM_COUNT {up}_PARAM_COUNT\n"
    )


@lru_cache(maxsize=None)
def target_signature(cc: str, flags: tuple[str, ...]) -> str:
    """What `cc flags` compiles for, as a hash: the compiler's predefined macros under those
    flags (`-E -dM`: its version and every instruction-set extension they enable, __AVX2__,
    __AVX512F__, ...) and, where a flag says `native`, this CPU's model and feature flags. The
    library cache keys on it: a cache shared between machines must not hand a library built
    with -march=native on an AVX-512 CPU to an AVX2 one."""
    key = hashlib.sha256()
    proc = subprocess.run([cc, *flags, "-E", "-dM", "-x", "c", os.devnull], capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["?"])[0]
        raise TenetError(f"{cc} cannot compile for this machine with {' '.join(flags)}: {first}")
    key.update("\n".join(sorted(proc.stdout.splitlines())).encode())
    if any("native" in f for f in flags):
        key.update(cpu_identity().encode())
    return key.hexdigest()[:16]


def cpuinfo_fields() -> dict[str, str]:
    """The first value of each key of Linux /proc/cpuinfo (empty where it cannot be read): the one
    reader behind the CPU's name, flags and identity."""
    try:
        lines = Path("/proc/cpuinfo").read_text(errors="replace").splitlines()
    except OSError:
        return {}
    seen: dict[str, str] = {}
    for line in lines:
        k, _, v = line.partition(":")
        k = k.strip()
        if k and k not in seen:
            seen[k] = v.strip()
    return seen


def cpu_features() -> set[str]:
    """This CPU's feature flags (x86 "flags", AArch64 "Features"; empty where unknown)."""
    fields = cpuinfo_fields()
    return set(fields.get("flags", fields.get("Features", "")).split())


def cpu_identity() -> str:
    """This CPU's model name and feature flags (Linux /proc/cpuinfo; else platform's words)."""
    wanted = ("model name", "flags", "Features", "CPU implementer", "CPU part", "isa")
    seen = {k: (" ".join(sorted(v.split())) if k in ("flags", "Features") else v)
            for k, v in cpuinfo_fields().items() if k in wanted}
    if not seen:
        return f"{platform.machine()} {platform.processor()}"
    return "; ".join(f"{k}={v}" for k, v in sorted(seen.items()))


# The int8 kernel paths of runtime_c/tenet_s8.h: (macro suffix, value) -> name, first match wins.
_S8_PATHS = ((("DSP", "1"), "dsp (SXTB16/SMLAD)"), (("DSP", "2"), "dsp-emulated"), (("AVX512", "1"), "avx512-vnni"),
             (("AVX2", "2"), "avx-vnni"), (("AVX2", "1"), "avx2"), (("NEON", "2"), "neon-dotprod"),
             (("NEON", "1"), "neon"), (("HOST", "1"), "host loop"))


def kernel_path(header: str | Path, flags: tuple[str, ...] = HOST_FLAGS) -> str:
    """Which build-time kernel path `header` takes under `flags` (the compiler's preprocessor
    decides, as it will when compiling): e.g. "avx2", "neon-dotprod", "simd 16 floats", "portable".
    Benchmarks print it so that a number always says what code produced it."""
    text = Path(header).read_text(encoding="utf-8")
    prefix = header_prefix(text).upper()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "which.c"
        src.write_text(f'#include "{Path(header).resolve()}"\n')
        proc = subprocess.run([compiler(), *flags, "-dM", "-E", str(src)], capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["?"])[0]
        raise TenetError(f"{compiler()} cannot preprocess {Path(header).name} with {' '.join(flags)}: {first}")
    macros = dict(line.split(None, 2)[1:3] for line in proc.stdout.splitlines()
                  if line.startswith(f"#define {prefix}_P_") and len(line.split(None, 2)) == 3)
    if f"{prefix}_P_F32_VW" in macros:
        vw = macros[f"{prefix}_P_F32_VW"].split()[0]
        return "portable" if vw == "0" else f"simd {vw} floats"
    for (suffix, value), name in _S8_PATHS:
        if macros.get(f"{prefix}_P_S8_{suffix}", "0").split()[0] == value:
            return name
    return "portable"


def _cache_root() -> Path:
    root = cache_dir() / "cpolicy"
    root.mkdir(parents=True, exist_ok=True)
    return root


def build(header: str | Path, kind: str = "shlib", flags: tuple[str, ...] = HOST_FLAGS) -> Path:
    """Compile `header` into the harness' shared library (kind="shlib") or benchmark executable
    (kind="bench"); cached by content hash, built in a temp dir and renamed (safe in parallel)."""
    header = Path(header)
    text = header.read_text(encoding="utf-8")
    prefix, bank = header_kind(text)
    source = harness_dir() / {"shlib": "policy_shlib.c", "bench": "policy_bench.c"}[kind]
    cc = compiler()
    key = hashlib.sha256()
    signature = target_signature(cc, tuple(flags))  # the CPU too, not the literal "-march=native"
    for part in (text, source.read_text(), (harness_dir() / "tenet_harness.h").read_text(), cc, *flags, kind, signature):
        key.update(part.encode())
        key.update(b"\0")
    out = _cache_root() / f"{kind}-{prefix}-{key.hexdigest()[:20]}{'.so' if kind == 'shlib' else ''}"
    if out.exists():
        return out
    with tempfile.TemporaryDirectory(dir=_cache_root()) as tmp:
        tmpdir = Path(tmp)
        (tmpdir / "policy.h").write_text(text, encoding="utf-8")
        (tmpdir / "tenet_harness_config.h").write_text(harness_config(tmpdir / "policy.h", prefix, bank))
        target = tmpdir / out.name
        cmd = [cc, *flags, *WARN_FLAGS, f"-I{tmpdir}", f"-I{harness_dir()}", str(source), "-o", str(target)]
        if kind == "shlib":
            cmd[1:1] = ["-shared", "-fPIC", "-fvisibility=hidden"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["?"])[0]
            raise TenetError(f"compiling {header.name} failed: {first}")
        os.replace(target, out)
    return out


@lru_cache(maxsize=1)
def _ffi():
    ffi = cffi.FFI()
    ffi.cdef(_CDEF)
    return ffi


class CPolicy:
    """A compiled header as a Python callable: obs (obs_dim,) -> act (act_dim,) float32 copy."""

    def __init__(self, library: Path):
        ffi = _ffi()
        self.library = Path(library)
        self._lib = ffi.dlopen(str(self.library))
        self.obs_dim = int(self._lib.tenet_harness_obs_dim())
        self.act_dim = int(self._lib.tenet_harness_act_dim())
        self.param_count = int(self._lib.tenet_harness_param_count())
        self.task_count = int(self._lib.tenet_harness_task_count())
        self._obs_shape = (self.obs_dim,)
        self._obs = np.zeros(self.obs_dim, dtype=np.float32)
        self._act = np.zeros(self.act_dim, dtype=np.float32)
        # pointers cast once; each call only copies the observation in
        self._obs_ptr = ffi.cast("const float *", self._obs.ctypes.data)
        self._act_ptr = ffi.cast("float *", self._act.ctypes.data)
        self._fn = self._lib.tenet_harness_act

    def _checked(self, obs) -> np.ndarray:
        """Anything but an ndarray of shape (obs_dim,): as an array, or a clear error."""
        obs = np.asarray(obs)
        if obs.shape != self._obs_shape:
            raise TenetError(f"observation must have shape ({self.obs_dim},), got {obs.shape}")
        return obs

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        # The hot path of every closed loop: an ndarray of the right shape (float32 or float64)
        # costs one casting assignment into the pre-cast buffer (`[...] =` is ~0.3 us cheaper
        # than np.copyto(casting="unsafe") and casts the same way), one C call and one copy out.
        if type(obs) is not np.ndarray or obs.shape != self._obs_shape:
            obs = self._checked(obs)
        self._obs[...] = obs
        self._fn(self._obs_ptr, self._act_ptr)
        return self._act.copy()

    def act_task(self, task: int, obs: np.ndarray) -> np.ndarray:
        """A bank's policy number `task` (a plain header is a bank of one); out of range -> zeros."""
        if type(obs) is not np.ndarray or obs.shape != self._obs_shape:
            obs = self._checked(obs)
        self._obs[...] = obs
        self._lib.tenet_harness_act_task(int(task), self._obs_ptr, self._act_ptr)
        return self._act.copy()

    def call_prepared(self) -> None:
        """Run the policy on the internal buffers (`obs_buffer` -> `act_buffer`): for benchmarks."""
        self._fn(self._obs_ptr, self._act_ptr)

    @property
    def obs_buffer(self) -> np.ndarray:
        return self._obs

    @property
    def act_buffer(self) -> np.ndarray:
        return self._act

    def batch(self, obs: np.ndarray) -> np.ndarray:
        """(n, obs_dim) -> (n, act_dim) in one C call."""
        ffi = _ffi()
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise TenetError(f"observations must have shape (n, {self.obs_dim}), got {obs.shape}")
        act = np.empty((obs.shape[0], self.act_dim), dtype=np.float32)
        self._lib.tenet_harness_act_batch(
            ffi.cast("const float *", obs.ctypes.data), ffi.cast("float *", act.ctypes.data), obs.shape[0]
        )
        return act


def load_header(header: str | Path) -> CPolicy:
    """Compile (or reuse) and load a generated header."""
    return CPolicy(build(header, "shlib"))


def compile_policy(policy, name: str = "tenet_policy", workdir: str | Path | None = None,
                   precision: str = "f32", calibration: np.ndarray | None = None) -> CPolicy:
    """A ConcretePolicy (or quantize.QuantizedPolicy) -> its header (in `workdir` or a temp dir)
    -> a loaded CPolicy. int8: `calibration` as in emit_c.render_header."""
    text = render_header(policy, name=name, filename=f"{name}.h", command="(in-process, tenet.codegen.host)",
                         precision=precision, calibration=calibration)
    if workdir is not None:
        path = Path(workdir) / f"{name}.h"
        path.write_text(text, encoding="utf-8")
        return load_header(path)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.h"
        path.write_text(text, encoding="utf-8")
        return load_header(path)  # the library is cached elsewhere; the header may go
