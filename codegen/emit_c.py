"""ConcretePolicy -> a self-contained C99 header (DESIGN.md §3.1).

Python computes, the template lays out: every literal, shape and comment line is prepared here
and handed to `templates/policy_<precision>.h.j2` as one flat context. The kernels are copied
from `runtime_c/` (the code ctest checks) with their `tenet_` / `TENET_` prefix renamed to the
header's private prefix `<name>_p_` / `<NAME>_P_` (never `__`, which C++ reserves), so headers with
different names coexist in one translation unit. Text from users and checkpoints reaches the
header only through `comment_text` (comments) and `c_string` (the bank's sentence table).

Precisions are a table (`_EMITTERS`): every template context is built here, float32, int8
(from a quantize.QuantizedPolicy: quantize computes the integers, this module lays them out) and
the policy bank of either.
"""

from __future__ import annotations

import keyword
import re
from functools import lru_cache
from importlib import resources
from typing import TYPE_CHECKING, Callable

import jinja2
import numpy as np

from tenet.cli import printable
from tenet.codegen import quantize
from tenet.codegen.quantize import QuantizedPolicy, concrete_policy
from tenet.codegen.sentence import check_distinct
from tenet.errors import TenetError
from tenet.suites import suite_class

if TYPE_CHECKING:  # for annotations only: instantiate imports torch, rendering needs numpy alone
    from tenet.codegen.instantiate import ConcretePolicy

GENERATOR_VERSION = "4"  # bump when the emitted C changes for the same inputs
DEFAULT_NAME = "tenet_policy"
ALIGN = 64  # bytes: a cache line, and enough for AVX-512 loads
VALUES_PER_LINE = 8
# int8 weight layouts (--mcu-layout): "size" the INTERLEAVED LAYOUT of int8 weights every kernel
# path reads; "speed" the W16 LAYOUT (runtime_c/tenet_s8.h), the same values widened to int16 so
# the Cortex-M DSP loop feeds SMLAD without sign extension (twice the weight flash)
MCU_LAYOUTS = ("size", "speed")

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


def private_prefix(name: str) -> str:
    """`<name>_p`: a header's private identifiers are `<name>_p_...`, its private macros
    `<NAME>_P_...`. No `__` (reserved in C++). Another --name cannot clash with them: its public
    names end in a fixed word (`_act`, `_OBS_DIM`, ...), its private ones in `_p_` again, and no
    private suffix is a public word or starts with `p_` (tests/test_hostile_export.py checks)."""
    return f"{name}_p"


def include_guard(name: str) -> str:
    """`<NAME>_P_H_<mask>`, mask = the hex bit mask of the name's lower-case letters: unique per
    exact name, so `--name reach` and `--name REACH` get different guards (the name in capitals
    and the mask give back the exact name)."""
    mask = sum(1 << k for k, ch in enumerate(name) if ch.islower())
    return f"{private_prefix(name).upper()}_H_{mask:X}"


def kernels_for(filename: str, prefix: str) -> str:
    """The KERNELS region of a runtime_c header with `tenet_`/`TENET_` -> `<prefix>_p_`/`<PREFIX>_P_`."""
    match = _KERNEL_REGION.search(runtime_source(filename))
    if match is None:
        raise TenetError(f"runtime_c/{filename} has no TENET-KERNELS region (broken install)")
    body = match.group(1)
    priv = private_prefix(prefix)
    body = re.sub(r"\btenet_", f"{priv}_", body)
    body = re.sub(r"\bTENET_", f"{priv.upper()}_", body)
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
    """Make arbitrary text safe inside a /* */ comment on one line: whitespace runs become one
    space, control, bidi and other invisible characters visible escapes (tenet.cli.printable, the
    terminal's escaping: a header must compile under -Werror, -Wbidi-chars included), `*/` and
    `/*` are broken up, and `??/` (a trigraph for a backslash, which gcc -std=c99 -Wall flags at
    a line's end) is written `?\\?/`."""
    text = printable(" ".join(str(text).split()))
    return text.replace("*/", "* /").replace("/*", "/ *").replace("??/", "?\\?/")


def _env() -> jinja2.Environment:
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
    """Index -> meaning rows for the header's manual, from the suite's own tables (empty for a
    suite without them, or one this install does not know)."""
    try:
        cls = suite_class(suite)
    except TenetError:
        return [], []
    return _rows(cls.obs_table), _rows(cls.act_table)


def _rows(table) -> list[str]:
    if not table:
        return []
    if isinstance(table, dict):
        items = list(table.items())
    else:
        items = [(str(i), v) for i, v in enumerate(table)]
    return [comment_text(f"{k:>7}  {v}") for k, v in items]


def sentence_context(policy: ConcretePolicy) -> dict:
    """The comment lines that say which sentence a weight set is for (per header, per bank entry)."""
    return {
        "sentence_comment": comment_text(f'"{policy.sentence}"'),
        "nearest_task": comment_text(policy.nearest.task),
        "nearest_text_comment": comment_text(f'"{policy.nearest.text}"'),
        "similarity": f"{policy.nearest.cosine:.3f}",
        "quantities_comment": comment_text(policy.quantities) if policy.quantities else "",
    }


def common_context(policy: ConcretePolicy, *, name: str, filename: str, command: str, precision: str) -> dict:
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
        "priv": private_prefix(name),
        "PRIV": private_prefix(name).upper(),
        "guard": include_guard(name),
        "filename": comment_text(filename),
        "generator": f"tenet-export (tenet.codegen generator {GENERATOR_VERSION})",
        **sentence_context(policy),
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


def _context_f32(policy: ConcretePolicy, ctx: dict) -> dict:
    """Float32: input-major weights (in, out) so the dense kernel's inner loop runs over outputs."""
    weight_bytes = 4 * policy.param_count
    normaliser_bytes = 4 * 2 * policy.spec.obs_dim
    for layer, (w, b) in zip(ctx["layers"], policy.layers):
        w_in_major = np.ascontiguousarray(np.asarray(w, dtype=np.float32).T)  # (in, out)
        layer["weights"] = c_array(w_in_major, row=w_in_major.shape[1], row_label="in")
        layer["bias"] = c_array(b)
    _precision_context(ctx, "policy_f32.h.j2", "tenet_f32.h", "float32",
                       "float32 weights and arithmetic (IEEE-754 binary32)", weight_bytes, normaliser_bytes)
    ctx.update(obs_mean=c_array(policy.obs_mean), obs_std=c_array(policy.obs_std))
    return ctx


def _precision_context(ctx: dict, template_name: str, kernel_file: str, title: str, text: str,
                       weight_bytes: int, normaliser_bytes: int) -> None:
    """The fields every precision sets: its template, its kernels (renamed) and its byte counts."""
    ctx.update(
        template_name=template_name,
        kernel_file=kernel_file,
        kernels=kernels_for(kernel_file, ctx["prefix"]),
        precision_title=title,
        precision_text=text,
        weight_bytes=weight_bytes,
        normaliser_bytes=normaliser_bytes,
        const_bytes=weight_bytes + normaliser_bytes,
    )


def _context_int8(q: QuantizedPolicy, ctx: dict) -> dict:
    return int8_context([q], ctx)


_EMITTERS: dict[str, Callable[..., dict]] = {"f32": _context_f32, "int8": _context_int8}
PRECISIONS = tuple(_EMITTERS)


def as_quantized(policy: ConcretePolicy | QuantizedPolicy, calibration: np.ndarray | None) -> QuantizedPolicy:
    """int8 needs a QuantizedPolicy: the given one, or `policy` quantised on `calibration`.

    Without either the header cannot be written here: the instructed task's expert states come
    from tenet.codegen.calibration.quantize_policy (which reads datasets; this module does not)."""
    if isinstance(policy, QuantizedPolicy):
        return policy
    if calibration is None:
        raise TenetError("int8 needs calibration observations or a quantised policy "
                         "(tenet.codegen.calibration.quantize_policy uses the instructed task's expert states)")
    return quantize.quantize_supplied(policy, calibration)


def weight_bytes(policy: ConcretePolicy, precision: str = "f32", mcu_layout: str = "size") -> int:
    """Bytes of weights the header stores for this precision (f32: 4 per parameter; int8 with
    --mcu-layout speed: one more byte per stored weight)."""
    if precision == "f32":
        return 4 * policy.param_count
    extra = 0
    if mcu_layout == "speed":
        sizes = [policy.spec.obs_dim, *policy.spec.hidden, policy.spec.act_dim]
        extra = sum(sizes[k + 1] * quantize.padded(sizes[k]) for k in range(len(sizes) - 1))
    return quantize.weight_bytes(policy) + extra


def check_mcu_layout(mcu_layout: str, precision: str) -> str:
    """A known --mcu-layout, and "speed" only with int8 (float32 has one layout)."""
    if mcu_layout not in MCU_LAYOUTS:
        raise TenetError(f"unknown --mcu-layout {mcu_layout!r} (choose from {', '.join(MCU_LAYOUTS)})")
    if mcu_layout != "size" and precision != "int8":
        raise TenetError("--mcu-layout speed is for --precision int8 only (float32 has one layout)")
    return mcu_layout


def render_header(policy: ConcretePolicy | QuantizedPolicy, *, name: str = DEFAULT_NAME, filename: str = "policy.h",
                  command: str = "", precision: str = "f32", calibration: np.ndarray | None = None,
                  mcu_layout: str = "size") -> str:
    """The header text for one concrete policy; deterministic for equal inputs.

    int8: `policy` a ready quantize.QuantizedPolicy, or a ConcretePolicy and `calibration` (n,
    obs_dim) observations for the activation scales (see as_quantized); `mcu_layout` one of
    MCU_LAYOUTS."""
    check_name(name)
    if precision not in _EMITTERS:
        raise TenetError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    check_mcu_layout(mcu_layout, precision)
    ctx = common_context(concrete_policy(policy), name=name, filename=filename, command=command,
                         precision=precision)
    if precision == "int8":
        ctx = int8_context([as_quantized(policy, calibration)], ctx, mcu_layout)
    else:
        ctx = _EMITTERS[precision](policy, ctx)
    return _template(ctx["template_name"]).render(**ctx)


def c_string(text: str) -> str:
    """A C string literal for arbitrary text: printable ASCII as is, everything else (and `?`,
    against trigraphs) as escapes; UTF-8 bytes become 3-digit octal escapes."""
    try:  # an undecodable byte (surrogateescape) stays that byte; any other lone surrogate too
        data = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:
        data = text.encode("utf-8", "surrogatepass")
    out = []
    for byte in data:
        ch = chr(byte)
        if ch in "\\\"?":
            out.append("\\" + ch)
        elif 0x20 <= byte < 0x7F:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def check_bank(policies: list[ConcretePolicy | QuantizedPolicy]) -> None:
    """A bank needs sentences that differ (by more than letter case) and policies of one
    checkpoint."""
    if not policies:
        raise TenetError("a policy bank needs at least one sentence")
    bases = [concrete_policy(p) for p in policies]
    check_distinct([base.sentence for base in bases])
    first = bases[0]
    for base in bases[1:]:
        if base.spec != first.spec or base.checkpoint_sha256 != first.checkpoint_sha256:
            raise TenetError("every policy of a bank must come from the same checkpoint")


def render_bank(policies: list[ConcretePolicy | QuantizedPolicy], *, name: str = DEFAULT_NAME, filename: str = "bank.h",
                command: str = "", precision: str = "f32", calibrations: list | None = None,
                mcu_layout: str = "size") -> str:
    """One header for several sentences: one shared kernel, one weight set per sentence,
    `<name>_act_task(task, obs, act)`, `<NAME>_TASK_COUNT` and `<name>_task_sentences[]`."""
    check_name(name)
    if precision not in _EMITTERS:
        raise TenetError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    check_mcu_layout(mcu_layout, precision)
    check_bank(policies)
    bases = [concrete_policy(p) for p in policies]
    ctx = common_context(bases[0], name=name, filename=filename, command=command, precision=precision)
    ctx["bank"] = True
    ctx["sentences_c"] = [c_string(b.sentence) for b in bases]
    if precision == "int8":
        cals = calibrations if calibrations is not None else [None] * len(policies)
        if len(cals) != len(policies):
            raise TenetError("one calibration set per bank sentence is needed")
        ctx = int8_context([as_quantized(p, c) for p, c in zip(policies, cals)], ctx, mcu_layout)
    else:
        ctx = _bank_context_f32(bases, ctx)
    return _template(ctx["template_name"]).render(**ctx)


def _bank_context_f32(policies: list[ConcretePolicy], ctx: dict) -> dict:
    """Float32 bank: the single-policy layout, once per sentence."""
    ctx = _context_f32(policies[0], ctx)
    tasks = []
    for k, p in enumerate(policies):
        layers = []
        for w, b in p.layers:
            w_in_major = np.ascontiguousarray(np.asarray(w, dtype=np.float32).T)  # (in, out)
            layers.append({"weights": c_array(w_in_major, row=w_in_major.shape[1], row_label="in"),
                           "bias": c_array(b)})
        tasks.append({"index": k, "flayers": layers, **sentence_context(p)})
    weight_bytes = 4 * policies[0].param_count * len(policies)
    ctx.update(template_name="policy_bank_f32.h.j2", tasks=tasks, weight_bytes=weight_bytes,
               const_bytes=weight_bytes + ctx["normaliser_bytes"])
    return ctx


def bank_weight_bytes(policies: list[ConcretePolicy | QuantizedPolicy], precision: str = "f32",
                      mcu_layout: str = "size") -> int:
    return sum(weight_bytes(concrete_policy(p), precision, mcu_layout) for p in policies)


# ------------------------------------------------------------------------------------------------
# int8 context: quantize computed the integers; here they become literals and comment lines

INT8_PER_LINE = 16


def c_int_array(values: np.ndarray, row: int | None = None, row_label: str = "out", per_line: int = INT8_PER_LINE,
                suffix: str = "") -> str:
    """Integer literals, `per_line` per line, with a `/* out o */` mark per row."""
    flat = np.asarray(values).reshape(-1).astype(np.int64)
    return c_literals([_c_int(int(v), suffix) for v in flat], row, row_label, per_line)


def _c_int(v: int, suffix: str) -> str:
    if v == -(2**31):
        return "(-2147483647 - 1)"
    return f"{v}{suffix}"


def w16_layout(w: np.ndarray) -> np.ndarray:
    """(n_out, row) int8 weights -> the flat int16 W16 LAYOUT (runtime_c/tenet_s8.h, --mcu-layout
    speed): blocks of 4 consecutive outputs (the last one shorter), within a block per group g of
    4 inputs per output the halfwords W[4g], W[4g+2], W[4g+1], W[4g+3] (the SMLAD pairs of the
    packed inputs (x0, x2) and (x1, x3))."""
    n_out, row = w.shape
    blocks = []
    for first in range(0, n_out, 4):
        block = w[first:first + 4].astype(np.int16)  # (nb, row)
        groups = block.reshape(block.shape[0], row // quantize.ROW_ALIGN, quantize.ROW_ALIGN)[:, :, [0, 2, 1, 3]]
        blocks.append(groups.transpose(1, 0, 2).reshape(-1))  # (row/4, nb, 4)
    return np.concatenate(blocks)


def task_context(q: quantize.QuantizedPolicy, index: int, mcu_layout: str = "size") -> dict:
    """Per-policy (per bank entry) literals and comment lines for policy_int8.h.j2."""
    layers = []
    for k, l in enumerate(q.layers):
        if mcu_layout == "speed":
            weights = c_int_array(w16_layout(l.w), row=4 * l.row, row_label="block")
        else:
            weights = c_int_array(quantize.interleaved(l.w), row=quantize.ROW_ALIGN * l.n_out, row_label="group")
        d = {"weights": weights, "bias": c_int_array(l.b, per_line=8)}
        if l.relu:
            d["mult"] = c_int_array(l.mult, per_line=8)
            d["shift"] = c_int_array(l.shift, per_line=16, suffix="u")
        else:
            d["deq"] = c_array(l.deq)
        layers.append(d)
    s_in = q.in_scales if q.in_scales is not None else np.array([q.layers[0].in_scale])
    scales = [f"input {float(np.min(s_in)):.6g}..{float(np.max(s_in)):.6g} per entry (normalised units)"]
    scales += [f"h{k} {l.out_scale:.6g}" for k, l in enumerate(q.layers) if l.relu]
    return {
        "index": index,
        "in_mul": c_array(q.in_mul),
        "qlayers": layers,
        "calibration_comment": comment_text(q.calibration),
        "scales_comment": comment_text("activation scales: " + ", ".join(scales)),
        "bias_clipped": sum(l.bias_clipped for l in q.layers),
        **sentence_context(q.policy),
    }


def int8_context(qs: list[quantize.QuantizedPolicy], ctx: dict, mcu_layout: str = "size") -> dict:
    """Shared part of the single-policy and bank int8 headers."""
    first = qs[0]
    for layer, ql in zip(ctx["layers"], first.layers):
        layer["row"] = ql.row
        layer["in_row_pad"] = ql.row - ql.n_in
    speed = mcu_layout == "speed"
    wbytes = sum(q.weight_bytes + (sum(l.n_out * l.row for l in q.layers) if speed else 0) for q in qs)
    normaliser_bytes = 4 * first.in_mean.shape[0]
    max_row = max(l.row for l in first.layers)
    int8_stack = sum(l.row for l in first.layers)
    ctx.setdefault("bank", False)
    _precision_context(ctx, "policy_int8.h.j2", "tenet_s8.h", "int8",
                       "int8 weights and activations, int32 accumulation (post-training quantisation)", wbytes,
                       normaliser_bytes)
    ctx.update(
        pad_needed=any(l["in_row_pad"] for l in ctx["layers"]),
        weight_bytes_one=first.weight_bytes,
        obs_mean=c_array(first.in_mean),
        tasks=[task_context(q, i, mcu_layout) for i, q in enumerate(qs)],
        mcu_layout=mcu_layout,
        wtype="int16_t" if speed else "int8_t",
        wsuffix="w16" if speed else "",
        scratch_words=max_row // 2,
        stack_bytes=int8_stack,
        stack_dsp_bytes=int8_stack + 4 * (max_row // 2),
        rounding_rule=quantize.ROUNDING_RULE,
        calibration_episodes=quantize.CALIBRATION_EPISODES,
        calibration_seed=quantize.CALIBRATION_SEED,
    )
    return ctx
