"""ConcretePolicy -> a self-contained C99 header (DESIGN.md §3.1).

Python computes, the template lays out: every literal, shape and comment line is prepared here
and handed to `templates/policy_<precision>.h.j2` as one flat context. The kernels are copied
from `runtime_c/` (the code ctest checks) with their `tenet_` prefix renamed to the header's
private prefix, so headers with different names coexist in one translation unit.

Precisions are a table (`_EMITTERS`): float32 is here; int8 plugs in as another entry whose
context builder lives in `codegen/quantize.py`.
"""

from __future__ import annotations

import keyword
import re
from functools import lru_cache
from importlib import resources
from typing import Callable

import numpy as np

from tenet.errors import TenetError

GENERATOR_VERSION = "1"  # bump when the emitted C changes for the same inputs
DEFAULT_NAME = "tenet_policy"
ALIGN = 64  # bytes: a cache line, and enough for AVX-512 loads
VALUES_PER_LINE = 8

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary bool true false asm "
    "class namespace new delete template this typename public private protected virtual".split()
)
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_KERNEL_REGION = re.compile(r"/\* TENET-KERNELS-BEGIN \*/\n(.*?)/\* TENET-KERNELS-END \*/", re.S)


def check_name(name: str) -> str:
    """A --name must make valid, non-reserved C identifiers for its functions and macros."""
    if not _IDENT.match(name) or "__" in name or name.endswith("_"):
        raise TenetError(
            f"--name {name!r} is not a usable C identifier prefix (letters, digits and single "
            "underscores, starting with a letter, e.g. 'reach_policy')"
        )
    if name in _C_KEYWORDS or keyword.iskeyword(name):
        raise TenetError(f"--name {name!r} is a C/C++ keyword")
    if len(name) > 40:
        raise TenetError(f"--name {name!r} is longer than 40 characters")
    return name


def runtime_source(filename: str) -> str:
    """Text of a file shipped in tenet.codegen.runtime_c (the checked kernels)."""
    return resources.files("tenet.codegen.runtime_c").joinpath(filename).read_text(encoding="utf-8")


def kernels_for(filename: str, prefix: str) -> str:
    """The KERNELS region of a runtime_c header with `tenet_`/`TENET_` -> `<prefix>__`/`<PREFIX>__`."""
    match = _KERNEL_REGION.search(runtime_source(filename))
    if match is None:
        raise TenetError(f"runtime_c/{filename} has no TENET-KERNELS region (broken install)")
    body = match.group(1)
    body = re.sub(r"\btenet_", f"{prefix}__", body)
    body = re.sub(r"\bTENET_", f"{prefix.upper()}__", body)
    return body.rstrip("\n")


def c_float(value: float) -> str:
    """Exact float32 literal: %.9g round-trips every binary32 value; valid C99 and C++98."""
    v = float(np.float32(value))
    if not np.isfinite(v):
        raise TenetError("cannot emit a non-finite weight")
    text = "%.9g" % v
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def c_literals(values: list[str], row: int | None = None, row_label: str = "in", per_line: int = VALUES_PER_LINE) -> str:
    """Lay out C literals: `per_line` per line, a `/* <row_label> i */` mark before each row."""
    row = row or len(values)
    lines: list[str] = []
    for start in range(0, len(values), row):
        chunk = values[start : start + row]
        if row < len(values):
            lines.append(f"    /* {row_label} {start // row} */")
        for k in range(0, len(chunk), per_line):
            lines.append("    " + ", ".join(chunk[k : k + per_line]) + ",")
    lines[-1] = lines[-1].rstrip(",")
    return "\n".join(lines)


def c_array(values: np.ndarray, row: int | None = None, row_label: str = "in") -> str:
    """float32 literals (exact), VALUES_PER_LINE per line, with a `/* in i */` mark per input row."""
    flat = np.asarray(values, dtype=np.float32).reshape(-1)
    return c_literals([c_float(v) for v in flat], row, row_label)


def comment_text(text: str) -> str:
    """Make arbitrary text safe inside a /* */ comment on one line."""
    text = " ".join(str(text).split())
    return text.replace("*/", "* /").replace("/*", "/ *")


def _env():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.PackageLoader("tenet.codegen", "templates"),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )


@lru_cache(maxsize=None)
def _template(name: str):
    return _env().get_template(name)


def io_tables(suite: str) -> tuple[list[str], list[str]]:
    """Index -> meaning rows for the header's manual, if the suite module provides them."""
    try:
        from tenet.suites import metaworld as mw
    except ImportError:  # pragma: no cover
        return [], []
    if suite not in ("mt10", "mt50", "ml1-pick-place"):
        return [], []
    obs = getattr(mw, "OBS_TABLE", None) or getattr(mw, "OBS_NAMES", None)
    act = getattr(mw, "ACT_TABLE", None) or getattr(mw, "ACT_NAMES", None)
    return _rows(obs), _rows(act)


def _rows(table) -> list[str]:
    if not table:
        return []
    if isinstance(table, dict):
        items = list(table.items())
    else:
        items = [(str(i), v) for i, v in enumerate(table)]
    return [comment_text(f"{k:>7}  {v}") for k, v in items]


def common_context(policy, *, name: str, filename: str, command: str, precision: str) -> dict:
    """Provenance and layout fields shared by every precision."""
    spec = policy.spec
    sizes = [spec.obs_dim, *spec.hidden, spec.act_dim]
    layers = []
    n_layers = len(sizes) - 1
    for k in range(n_layers):
        last = k == n_layers - 1
        in_name = "x" if k == 0 else f"h{k - 1}"
        out_name = "y" if last else f"h{k}"
        layers.append(
            {
                "n_in": sizes[k],
                "n_out": sizes[k + 1],
                "in_var": in_name,
                "out_var": out_name,
                "in_name": in_name,
                "out_name": out_name,
                "relu": not last,
                "act_text": "" if last else "relu(",
                "act_close": "" if last else ")",
            }
        )
    width = max(len(f"{l['out_name']} = {l['act_text']}W{k} {l['in_name']} + b{k}{l['act_close']}") for k, l in enumerate(layers))
    for k, l in enumerate(layers):
        text = f"{l['out_name']} = {l['act_text']}W{k} {l['in_name']} + b{k}{l['act_close']}"
        l["pad"] = " " * (width - len(text) + 3)
    scratch = sizes  # x, every hidden layer, y
    stack_bytes = 4 * sum(scratch)
    obs_table, act_table = io_tables(policy.suite)
    arch = " -> ".join([str(spec.obs_dim)] + [f"{h} {spec.activation}" for h in spec.hidden] + [str(spec.act_dim)])
    return {
        "prefix": name,
        "PREFIX": name.upper(),
        "filename": comment_text(filename),
        "generator": f"tenet-export (tenet.codegen generator {GENERATOR_VERSION})",
        "sentence_comment": comment_text(f'"{policy.sentence}"'),
        "nearest_task": comment_text(policy.nearest.task),
        "nearest_text_comment": comment_text(f'"{policy.nearest.text}"'),
        "similarity": f"{policy.nearest.cosine:.3f}",
        "checkpoint_name": comment_text(policy.checkpoint_path.name),
        "checkpoint_sha256": policy.checkpoint_sha256,
        "encoder": comment_text(policy.encoder),
        "pooling": comment_text(policy.pooling),
        "suite": comment_text(policy.suite),
        "architecture": f"{arch} MLP",
        "param_count": spec.param_count,
        "command": command,
        "command_comment": comment_text(command),
        "obs_dim": spec.obs_dim,
        "act_dim": spec.act_dim,
        "layers": layers,
        "last_var": layers[-1]["out_var"],
        "align": ALIGN,
        "stack_bytes": stack_bytes,
        "stack_text": "x[OBS_DIM] + one array per layer output",
        "obs_table": obs_table,
        "act_table": act_table,
        "format_version": GENERATOR_VERSION,
        "precision": precision,
    }


def _context_f32(policy, ctx: dict) -> dict:
    """Float32: input-major weights (in, out) so the dense kernel's inner loop runs over outputs."""
    weight_bytes = 4 * policy.param_count
    normaliser_bytes = 4 * 2 * policy.spec.obs_dim
    for layer, (w, b) in zip(ctx["layers"], policy.layers):
        w_in_major = np.ascontiguousarray(np.asarray(w, dtype=np.float32).T)  # (in, out)
        layer["weights"] = c_array(w_in_major, row=w_in_major.shape[1], row_label="in")
        layer["bias"] = c_array(b)
    ctx.update(
        template_name="policy_f32.h.j2",
        kernel_file="tenet_f32.h",
        kernels=kernels_for("tenet_f32.h", ctx["prefix"]),
        precision_title="float32",
        precision_text="float32 weights and arithmetic (IEEE-754 binary32)",
        weight_bytes=weight_bytes,
        normaliser_bytes=normaliser_bytes,
        const_bytes=weight_bytes + normaliser_bytes,
        obs_mean=c_array(policy.obs_mean),
        obs_std=c_array(policy.obs_std),
    )
    return ctx


def _context_int8(policy, ctx: dict) -> dict:
    try:
        from tenet.codegen import quantize  # provided by the int8 issue
    except ImportError:
        raise TenetError("int8 export is not implemented yet (use --precision f32)") from None
    return quantize.header_context(policy, ctx)


_EMITTERS: dict[str, Callable[[object, dict], dict]] = {"f32": _context_f32, "int8": _context_int8}
PRECISIONS = tuple(_EMITTERS)


def weight_bytes(policy, precision: str = "f32") -> int:
    """Bytes of weights the header stores for this precision (f32: 4 per parameter)."""
    if precision == "f32":
        return 4 * policy.param_count
    from tenet.codegen import quantize

    return quantize.weight_bytes(policy)


def render_header(policy, *, name: str = DEFAULT_NAME, filename: str = "policy.h", command: str = "",
                  precision: str = "f32", calibration: np.ndarray | None = None) -> str:
    """The header text for one concrete policy; deterministic for equal inputs.

    int8 only: `calibration` (n, obs_dim) observations for the activation scales; None takes the
    instructed task's expert states (quantize.calibration_observations). `policy` may also be a
    ready quantize.QuantizedPolicy."""
    check_name(name)
    if precision not in _EMITTERS:
        raise TenetError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    base = getattr(policy, "policy", policy)  # a QuantizedPolicy carries its ConcretePolicy
    ctx = common_context(base, name=name, filename=filename, command=command, precision=precision)
    if precision == "int8":
        ctx["calibration"] = calibration
    ctx = _EMITTERS[precision](policy, ctx)
    return _template(ctx["template_name"]).render(**ctx)


def c_string(text: str) -> str:
    """A C string literal for arbitrary text: printable ASCII as is, everything else (and `?`,
    against trigraphs) as escapes; UTF-8 bytes become 3-digit octal escapes."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in "\\\"?":
            out.append("\\" + ch)
        elif 0x20 <= byte < 0x7F:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def check_bank(policies: list) -> None:
    """A bank needs sentences that are all different and policies of one architecture."""
    if not policies:
        raise TenetError("a policy bank needs at least one sentence")
    seen: dict[str, int] = {}
    for k, p in enumerate(policies):
        base = getattr(p, "policy", p)
        if base.sentence in seen:
            raise TenetError(f"duplicate sentence in the bank: \"{base.sentence}\" (tasks {seen[base.sentence]} and {k})")
        seen[base.sentence] = k
    first = getattr(policies[0], "policy", policies[0])
    for p in policies[1:]:
        base = getattr(p, "policy", p)
        if base.spec != first.spec or base.checkpoint_sha256 != first.checkpoint_sha256:
            raise TenetError("every policy of a bank must come from the same checkpoint")


def render_bank(policies: list, *, name: str = DEFAULT_NAME, filename: str = "bank.h", command: str = "",
                precision: str = "f32", calibrations: list | None = None) -> str:
    """One header for several sentences: one shared kernel, one weight set per sentence,
    `<name>_act_task(task, obs, act)`, `<NAME>_TASK_COUNT` and `<name>_task_sentences[]`."""
    check_name(name)
    if precision not in _EMITTERS:
        raise TenetError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    check_bank(policies)
    bases = [getattr(p, "policy", p) for p in policies]
    ctx = common_context(bases[0], name=name, filename=filename, command=command, precision=precision)
    ctx["bank"] = True
    ctx["sentences_c"] = [c_string(b.sentence) for b in bases]
    if precision == "int8":
        from tenet.codegen import quantize

        cals = calibrations if calibrations is not None else [None] * len(policies)
        if len(cals) != len(policies):
            raise TenetError("one calibration set per bank sentence is needed")
        qs = [p if isinstance(p, quantize.QuantizedPolicy) else quantize.quantize_policy(p, c)
              for p, c in zip(policies, cals)]
        ctx = quantize.int8_context(qs, ctx)
    else:
        ctx = _bank_context_f32(bases, ctx)
    return _template(ctx["template_name"]).render(**ctx)


def _bank_context_f32(policies: list, ctx: dict) -> dict:
    """Float32 bank: the single-policy layout, once per sentence."""
    ctx = _context_f32(policies[0], ctx)
    tasks = []
    for k, p in enumerate(policies):
        layers = []
        for w, b in p.layers:
            w_in_major = np.ascontiguousarray(np.asarray(w, dtype=np.float32).T)  # (in, out)
            layers.append({"weights": c_array(w_in_major, row=w_in_major.shape[1], row_label="in"),
                           "bias": c_array(b)})
        tasks.append({
            "index": k,
            "flayers": layers,
            "sentence_comment": comment_text(f'"{p.sentence}"'),
            "nearest_task": comment_text(p.nearest.task),
            "nearest_text_comment": comment_text(f'"{p.nearest.text}"'),
            "similarity": f"{p.nearest.cosine:.3f}",
        })
    weight_bytes = 4 * policies[0].param_count * len(policies)
    ctx.update(template_name="policy_bank_f32.h.j2", tasks=tasks, weight_bytes=weight_bytes,
               const_bytes=weight_bytes + ctx["normaliser_bytes"])
    return ctx


def bank_weight_bytes(policies: list, precision: str = "f32") -> int:
    return sum(weight_bytes(getattr(p, "policy", p), precision) for p in policies)
