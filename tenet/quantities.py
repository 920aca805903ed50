"""Numbers with units read from a sentence: the quantity channel beside the text embedding.

Why: a frozen sentence encoder blurs numbers ("1.7" and "2.7 m/s" embed almost alike; a linear
readout of MiniLM errs 0.27 m/s on held-out Cheetah-Vel speeds), so a policy conditioned on the
embedding alone cannot follow a number it was not trained on.  This module reads the numbers
deterministically: digits or simple number words ("one point five", "ninety"), signs, units
(m/s, km/h, cm/s; degrees, °, radians; m, cm, mm) and coordinate labels ("x = 0.1",
"(10, 85, 20) cm", "12 cm across", "a height of 20 cm").  A suite names the slots it reads
(`QuantitySlot`: the heading of Ant-Dir, the speed of Cheetah-Vel, the goal x, y, z of ML1); the
values, in the suite's units, become a small feature vector (Fourier features, fixed slot order)
that the hypernetwork's projection sees beside the embedding (`tenet-train --quantities on`).

A direction along the suite's axis (Cheetah-Dir: +1 forward, -1 backward) is read the same way,
from direction words and phrases instead of numbers ("backwards", "in reverse", "nose first",
"toward negative x"): the encoder puts a sentence and its opposite twin almost on top of each other.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass

import numpy as np

from tenet.errors import TenetError

FORMAT_VERSION = 2
"""Of the quantity spec a checkpoint records; a newer one is refused with one line."""
KINDS = ("speed", "angle", "length", "direction")
KIND_VERSION = {"direction": 2}
"""The spec version a kind first appeared in: a spec is written with the lowest version that can
read it, so checkpoints of the older kinds stay version 1 (older TeNets load them) and one with a
direction is refused by an older TeNet with its one-line "upgrade TeNet"."""
FREQUENCIES = (1, 2, 4, 8)  # Fourier features of a range-normalised scalar: sin/cos(pi f u)
HARMONICS = (1, 2, 3, 4)  # of an angle: cos/sin(k theta)


class QuantityError(TenetError):
    """A sentence whose numbers cannot be read unambiguously (one line, names the token)."""


@dataclass(frozen=True)
class Quantity:
    """One number with its kind, in the kind's base unit (m/s, degrees, metres)."""

    kind: str
    value: float
    label: str  # "x", "y", "z" for a coordinate, else ""
    text: str  # as written, for messages


@dataclass(frozen=True)
class QuantitySlot:
    """A number a suite's sentences carry, in the suite's unit; low/high: the training range."""

    name: str
    kind: str
    unit: str
    label: str = ""
    low: float = 0.0
    high: float = 1.0

    @property
    def feature_dim(self) -> int:
        if self.kind == "direction":
            return 2  # presence bit, the sign
        return 1 + 2 * len(HARMONICS) if self.kind == "angle" else 2 + 2 * len(FREQUENCIES)


# ---- units --------------------------------------------------------------------------------------

_TO_BASE = {  # unit as written (lower case) -> (kind, factor to the base unit)
    "m/s": ("speed", 1.0), "m s^-1": ("speed", 1.0), "m s-1": ("speed", 1.0), "mps": ("speed", 1.0),
    "metres per second": ("speed", 1.0), "meters per second": ("speed", 1.0), "metre per second": ("speed", 1.0),
    "meter per second": ("speed", 1.0), "metres a second": ("speed", 1.0), "meters a second": ("speed", 1.0),
    "metres each second": ("speed", 1.0), "meters each second": ("speed", 1.0),
    "km/h": ("speed", 1 / 3.6), "kph": ("speed", 1 / 3.6), "kilometres per hour": ("speed", 1 / 3.6),
    "kilometers per hour": ("speed", 1 / 3.6), "cm/s": ("speed", 0.01), "centimetres per second": ("speed", 0.01),
    "centimeters per second": ("speed", 0.01),
    "degrees": ("angle", 1.0), "degree": ("angle", 1.0), "deg": ("angle", 1.0), "°": ("angle", 1.0),
    "radians": ("angle", 180.0 / math.pi), "radian": ("angle", 180.0 / math.pi), "rad": ("angle", 180.0 / math.pi),
    "cm": ("length", 0.01), "centimetres": ("length", 0.01), "centimeters": ("length", 0.01),
    "centimetre": ("length", 0.01), "centimeter": ("length", 0.01),
    "mm": ("length", 0.001), "millimetres": ("length", 0.001), "millimeters": ("length", 0.001),
    "m": ("length", 1.0), "metres": ("length", 1.0), "meters": ("length", 1.0), "metre": ("length", 1.0),
    "meter": ("length", 1.0),
}
SUITE_UNITS = {"m/s": ("speed", 1.0), "deg": ("angle", 1.0), "cm": ("length", 0.01), "m": ("length", 1.0),
               "sign": ("direction", 1.0)}  # sign: +1 along the suite's axis (forward), -1 against it
_UNIT_RE = "|".join(re.escape(u) for u in sorted(_TO_BASE, key=len, reverse=True))
# a unit right after a number: optional space, closing bracket ("(1, 2, 3) cm") or hyphen ("90-degree")
_UNIT_AFTER = re.compile(rf"\s*[)\]]?\s*-?\s*({_UNIT_RE})(?![a-z])", re.IGNORECASE)
_IN_UNIT = re.compile(rf"\bin\s+({_UNIT_RE})(?![a-z])", re.IGNORECASE)  # "(in cm)", "measured in centimetres"

# ---- numbers ------------------------------------------------------------------------------------

_SMALL = {w: i for i, w in enumerate(
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen "
    "sixteen seventeen eighteen nineteen".split())}
_TENS = {w: 10 * (i + 2) for i, w in enumerate("twenty thirty forty fifty sixty seventy eighty ninety".split())}
_WORD = r"(?:" + "|".join(sorted([*_SMALL, *_TENS, "hundred", "point", "minus", "negative", "and", "a"],
                                  key=len, reverse=True)) + r")"
_WORDS = re.compile(rf"\b{_WORD}(?:[\s-]+{_WORD})*\b", re.IGNORECASE)
_DIGITS = re.compile(r"(?<![\w.])([-+\u2212]?)(\d+(?:\.\d+)?|\.\d+)(?![\d.]*\d)")
_MALFORMED = re.compile(r"\d*\.\.+\d+|\d+\.\d+\.\d+|\d+\.(?=\s*(?:m/s|degrees|cm)\b)")


def _words_value(text: str) -> float | None:
    """'one point five' -> 1.5, 'ninety' -> 90, 'two hundred and ten' -> 210, 'minus forty-five' -> -45."""
    tokens = [t for t in re.split(r"[\s-]+", text.lower()) if t and t not in ("and",)]
    sign = 1.0
    if tokens and tokens[0] in ("minus", "negative"):
        sign, tokens = -1.0, tokens[1:]
    if tokens and tokens[0] == "a":  # "a hundred"
        tokens = ["one", *tokens[1:]]
    if not tokens or any(t in ("minus", "negative", "a") for t in tokens):
        return None
    if "point" in tokens:
        i = tokens.index("point")
        whole, frac = tokens[:i], tokens[i + 1:]
        if not frac or any(t not in _SMALL or _SMALL[t] > 9 for t in frac):
            return None
        base = _words_value(" ".join(whole)) if whole else 0.0
        if base is None:
            return None
        return sign * (base + float("0." + "".join(str(_SMALL[t]) for t in frac)))
    total, current = 0, 0
    for t in tokens:
        if t in _SMALL:
            if current % 10 or (current and current < 10):
                return None  # "five six": two numbers, not one
            current += _SMALL[t]
        elif t in _TENS:
            if current % 100:
                return None
            current += _TENS[t]
        elif t == "hundred":
            if current == 0 or current >= 100:
                return None
            current *= 100
        else:
            return None
    total += current
    return sign * float(total)


@dataclass(frozen=True)
class _Number:
    value: float
    start: int
    end: int
    text: str


def _numbers(sentence: str) -> list[_Number]:
    found = [_Number((-1.0 if m.group(1) in ("-", "\u2212") else 1.0) * float(m.group(2)), m.start(), m.end(),
                     m.group(0)) for m in _DIGITS.finditer(sentence)]
    for m in _WORDS.finditer(sentence):
        text = m.group(0).strip()
        if not re.search(r"[a-z]", text, re.I) or text.lower() in ("a", "and", "point"):
            continue
        value = _words_value(text)
        if value is not None and _UNIT_AFTER.match(sentence, m.end()):  # word numbers count only with a unit
            found.append(_Number(value, m.start(), m.end(), text))
    return sorted(found, key=lambda n: n.start)


# ---- labels -------------------------------------------------------------------------------------

_LABEL_BEFORE = re.compile(r"(?:\b([xyz])\s*(?:=|:|\bat\b|\bof\b|\bis\b)?\s*|\b(height)\s*(?:of\s*)?)$", re.IGNORECASE)
_LABEL_AFTER = re.compile(r"^\s*(across|forward|up|high)\b", re.IGNORECASE)
_AFTER_AXIS = {"across": "x", "forward": "y", "up": "z", "high": "z"}


def parse_quantities(sentence: str) -> list[Quantity]:
    """Every number of `sentence` with its kind ("" when it has no unit and none can be inferred),
    in base units (m/s, degrees, metres), with its coordinate label where one is written."""
    bad = _MALFORMED.search(sentence)
    if bad:
        raise QuantityError(f"malformed number {bad.group(0)!r} in {sentence!r}")
    numbers = _numbers(sentence)
    default = _IN_UNIT.search(sentence)
    out: list[tuple[_Number, str, float, str]] = []  # number, kind, factor, label
    for n in numbers:
        unit = _UNIT_AFTER.match(sentence, n.end)
        kind, factor = _TO_BASE[unit.group(1).lower()] if unit else ("", 1.0)
        end = unit.end() if unit else n.end
        label = ""
        before = _LABEL_BEFORE.search(sentence[max(0, n.start - 12):n.start])
        if before:
            label = (before.group(1) or "z").lower()
        else:
            after = _LABEL_AFTER.match(sentence[end:end + 16])
            if after:
                label = _AFTER_AXIS[after.group(1).lower()]
        out.append((n, kind, factor, label))
    # numbers without a unit take the next unit of the same clause ("x 1, y 2, z 3 cm", "(1, 2, 3) cm"),
    # else a stated "in cm" anywhere
    for i, (n, kind, factor, label) in enumerate(out):
        if kind:
            continue
        for m, kind2, factor2, _ in out[i + 1:]:
            if re.search(r"[.;!?]\s", sentence[n.end:m.start]):
                break
            if kind2:
                kind, factor = kind2, factor2
                break
        if not kind and default:
            kind, factor = _TO_BASE[default.group(1).lower()]
        out[i] = (n, kind, factor, label)
    return [Quantity(kind, n.value * factor, label, n.text) for n, kind, factor, label in out]


# ---- directions ---------------------------------------------------------------------------------

# Whole words and phrases only (a space in a phrase matches spaces or hyphens), and only forms that
# mean the direction wherever they stand: "back" alone ("turn back", "get back up") and "head" alone
# (the verb) are left out.  Matches do not overlap and the leftmost wins, so "the opposite way it
# faces" is one backward phrase and not also the forward "the way it faces".
_FACING = r"(?:faces|facing|points|pointing)"
_BEARER = r"(?:it|you|the cheetah|the robot|the body|the animal)"
_WHOSE = r"(?:its|the|your|the cheetah['’]s|the robot['’]s)"
FORWARD_PHRASES = (
    rf"(?:the )?(?:way|direction) (?:that )?(?:{_BEARER}|{_WHOSE} (?:head|nose)) (?:is )?{_FACING}",
    rf"{_WHOSE} (?:head|nose) (?:is )?{_FACING}",
    r"nose first", r"head first", r"headfirst",
    r"(?:to|toward|towards|for) the front", r"frontwards?",
    r"forwards?", r"ahead", r"onwards?",
    r"(?:positive|increasing) x", r"\+\s?x",
)
BACKWARD_PHRASES = (
    rf"(?:the )?opposite (?:way|direction)(?: (?:from|to|of) (?:the way|the direction|where))?"
    rf"(?: (?:that )?{_BEARER} (?:is )?{_FACING})?",
    rf"opposite (?:from|to|of) (?:the way|the direction|where) (?:that )?{_BEARER} (?:is )?{_FACING}",
    rf"{_WHOSE} tail (?:is )?{_FACING}",
    r"tail first", r"rear first",
    r"(?:to|toward|towards|for) the (?:rear|back)", r"rearwards?",
    r"backwards?", r"in reverse", r"revers(?:e|es|ing)", r"retreat(?:s|ing)?", r"backpedal(?:s|ing|ling)?",
    r"behind",
    r"(?:negative|decreasing) x", r"[-\u2212]\s?x",
)
# set phrases that hold a direction word without meaning a direction of travel
IDIOMS = (
    r"go(?:es)? ahead and", r"ahead of (?:time|schedule)", r"look(?:s|ed|ing)? forward to",
    r"(?:leave|leaves|leaving|left)\b[^.,;!?]{0,40}?\bbehind", r"(?:fall|falls|falling|fell) behind",
    r"behind schedule",
)


def _phrase_re(phrases: tuple[str, ...]) -> str:
    return "|".join(p.replace(" ", r"[\s-]+") for p in phrases)


_DIRECTION_RE = re.compile(
    rf"(?<!\w)(?:(?P<fwd>{_phrase_re(FORWARD_PHRASES)})|(?P<bwd>{_phrase_re(BACKWARD_PHRASES)}))(?![\w])",
    re.IGNORECASE)
_IDIOM_RE = re.compile(rf"\b(?:{_phrase_re(IDIOMS)})\b", re.IGNORECASE)


# a negator right before a direction phrase, at most one word between ("never in reverse", "don't
# run backward", "rather than forward"), takes that phrase out; "never stop running forward" keeps it
NEGATORS = (r"not", r"never", r"no", r"nor", r"\w+n['’]t", r"dont", r"instead of", r"rather than", r"without",
            r"avoid(?:ing)?")
_NEGATED_RE = re.compile(rf"(?<!\w)(?:{_phrase_re(NEGATORS)})(?:[\s-]+[\w'’]+)?[\s-]+$", re.IGNORECASE)


def parse_directions(sentence: str) -> list[Quantity]:
    """Every direction phrase of `sentence` in order, less negated ones: +1 forward, -1 backward
    (kind "direction")."""
    masked = _IDIOM_RE.sub(lambda m: " " * len(m.group(0)), sentence)  # same length: texts keep their place
    return [Quantity("direction", 1.0 if m.group("fwd") else -1.0, "", sentence[m.start():m.end()])
            for m in _DIRECTION_RE.finditer(masked) if not _NEGATED_RE.search(masked[:m.start()])]


# ---- slots and features ---------------------------------------------------------------------------

def read_slots(sentence: str, slots: tuple[QuantitySlot, ...]) -> np.ndarray:
    """The slots' values in their units, NaN where the sentence gives none.

    A slot with a label takes the number with that label, else the next unlabelled number of its
    kind in order ("(10, 85, 20) cm" fills x, y, z); a slot without one takes the sentence's one
    number of its kind (two different ones are an error), or its one bare number.  A direction slot
    takes the sentence's direction words (both directions named are an error)."""
    numbers = [s for s in slots if s.kind != "direction"]
    found = parse_quantities(sentence) if numbers else []
    values = np.full(len(slots), np.nan)
    used: set[int] = set()
    for i, slot in enumerate(slots):
        if slot.kind == "direction":
            values[i] = _read_direction(sentence, slot)
            continue
        factor = SUITE_UNITS[slot.unit][1]
        if slot.label:
            picks = [k for k, q in enumerate(found) if q.label == slot.label and q.kind in (slot.kind, "")]
            if not picks:
                picks = [k for k, q in enumerate(found) if not q.label and q.kind in (slot.kind, "") and k not in used]
            if picks:
                q = found[picks[0]]
                used.add(picks[0])
                values[i] = q.value / factor if q.kind else q.value
            continue
        typed = [q for q in found if q.kind == slot.kind]
        distinct = sorted({round(q.value, 9) for q in typed})
        if len(distinct) > 1:
            shown = " and ".join(q.text for q in typed[:2])
            raise QuantityError(f"two different {slot.name} values ({shown}) in {sentence!r}")
        if typed:
            values[i] = typed[0].value / factor
        else:
            bare = [q for q in found if not q.kind]
            if len(bare) == 1 and len(found) == 1:
                values[i] = bare[0].value
    return values


def _read_direction(sentence: str, slot: QuantitySlot) -> float:
    """+1 or -1, NaN where the sentence names no direction; both named is an error, as two speeds are."""
    found = parse_directions(sentence)
    if len({q.value for q in found}) > 1:
        first = found[0]
        other = next(q for q in found if q.value != first.value)
        shown = f"{first.text} and {other.text}"
        raise QuantityError(f"two different {slot.name} values ({shown}) in {sentence!r}")
    return found[0].value if found else math.nan


def feature_dim(slots: tuple[QuantitySlot, ...]) -> int:
    return sum(s.feature_dim for s in slots)


def features(values: np.ndarray, slots: tuple[QuantitySlot, ...]) -> np.ndarray:
    """(n, n_slots) slot values -> (n, feature_dim) float32: per slot a presence bit, then for an
    angle cos/sin of its harmonics, for a direction its sign, for a scalar its range-normalised
    value u and sin/cos(pi f u).

    u is clipped to the training range [0, 1]: a number beyond it (which gets the extrapolation
    warning) asks for the nearest trained behaviour, e.g. the fastest trained speed, instead of
    feeding g Fourier features it never saw, which gave a policy slower than its own fastest."""
    values = np.atleast_2d(np.asarray(values, np.float64))
    parts = []
    for j, slot in enumerate(slots):
        v = values[:, j]
        present = np.isfinite(v)
        x = np.where(present, v, 0.0)
        if slot.kind == "direction":
            block = np.stack([np.ones(len(x)), np.sign(x)], axis=1)
        elif slot.kind == "angle":
            theta = np.radians(x)[:, None] * np.asarray(HARMONICS)
            block = np.concatenate([np.ones((len(x), 1)), np.cos(theta), np.sin(theta)], axis=1)
        else:
            u = np.clip((x - slot.low) / max(slot.high - slot.low, 1e-9), 0.0, 1.0)
            angle = np.pi * u[:, None] * np.asarray(FREQUENCIES)
            block = np.concatenate([np.ones((len(x), 1)), u[:, None], np.sin(angle), np.cos(angle)], axis=1)
        parts.append(np.where(present[:, None], block, 0.0))
    return np.concatenate(parts, axis=1).astype(np.float32) if parts else np.zeros((len(values), 0), np.float32)


def sentence_features(sentences: list[str], slots: tuple[QuantitySlot, ...]) -> np.ndarray:
    """(len(sentences), feature_dim) features of what each sentence says."""
    if not slots:
        return np.zeros((len(sentences), 0), np.float32)
    return features(np.stack([read_slots(s, slots) for s in sentences]), slots)


def fitted_slots(slots: tuple[QuantitySlot, ...], sentences: list[str]) -> tuple[QuantitySlot, ...]:
    """The slots with low/high set to the range the training sentences span (angles: 0..360,
    directions: -1..1)."""
    values = np.stack([read_slots(s, slots) for s in sentences])
    out = []
    for j, slot in enumerate(slots):
        column = values[:, j][np.isfinite(values[:, j])]
        if slot.kind == "angle":
            low, high = 0.0, 360.0
        elif column.size == 0:
            raise TenetError(f"no training sentence names the {slot.name} ({slot.unit}); --quantities on needs them")
        elif slot.kind == "direction":
            low, high = -1.0, 1.0
        else:
            low, high = float(column.min()), float(column.max())
        out.append(QuantitySlot(slot.name, slot.kind, slot.unit, slot.label, low, high))
    return tuple(out)


def outside_range(values: np.ndarray, slots: tuple[QuantitySlot, ...]) -> list[str]:
    """Human-readable notes for scalar slot values outside the training range (angles wrap; a
    direction is only ever +1 or -1)."""
    notes = []
    for v, slot in zip(np.asarray(values, np.float64).ravel(), slots):
        if slot.kind not in ("angle", "direction") and np.isfinite(v) and not slot.low - 1e-9 <= v <= slot.high + 1e-9:
            edge = slot.low if v < slot.low else slot.high
            notes.append(f"{slot.name} {v:g} {slot.unit} is outside the training range "
                         f"{slot.low:g}..{slot.high:g} {slot.unit}: the policy acts as for {edge:g} {slot.unit}")
    return notes


def reading_notes(values: np.ndarray, slots: tuple[QuantitySlot, ...]) -> list[str]:
    """Warnings about what a sentence gave: numbers beyond the training range, slots it left empty."""
    values = np.asarray(values, np.float64).ravel()
    notes = [f"{note}: the policy extrapolates" for note in outside_range(values, slots)]
    return notes + [f"the sentence names no {s.name}: the policy sees it as absent"
                    for s, v in zip(slots, values) if not np.isfinite(v)]


def describe(values: np.ndarray, slots: tuple[QuantitySlot, ...]) -> str:
    """'velocity 1.5 m/s' / 'x 10 cm, y 85 cm, z 20 cm' / 'direction -1 (backward)' / 'heading none'."""
    def one(v: float, s: QuantitySlot) -> str:
        if not np.isfinite(v):
            return f"{s.name} none"
        if s.kind == "direction":
            return f"{s.name} {v:+g} ({'forward' if v > 0 else 'backward'})"
        return f"{s.name} {v:g} {s.unit}"
    return ", ".join(one(v, s) for v, s in zip(np.asarray(values, np.float64).ravel(), slots))


def spec_to_dict(slots: tuple[QuantitySlot, ...]) -> dict:
    """The slots as a checkpoint records them, at the lowest spec version that reads their kinds."""
    version = max([1, *(KIND_VERSION.get(s.kind, 1) for s in slots)])
    return {"format_version": version, "slots": [asdict(s) for s in slots]}


def spec_from_dict(spec: dict) -> tuple[QuantitySlot, ...]:
    """The slots a checkpoint recorded; a spec from a newer TeNet is refused with one line."""
    version = spec.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise TenetError(f"this TeNet cannot read quantities of format {version!r} (it reads {FORMAT_VERSION}); "
                         f"upgrade TeNet to use this checkpoint")
    slots = []
    for s in spec.get("slots", []):
        try:
            if s["kind"] not in KINDS or s["unit"] not in SUITE_UNITS:
                raise ValueError(s["kind"])
            slot = QuantitySlot(str(s["name"]), s["kind"], s["unit"], str(s.get("label", "")), float(s["low"]),
                                float(s["high"]))
        except (KeyError, TypeError, ValueError):
            raise TenetError(f"unreadable quantity slot {str(s)[:80]!r}") from None
        if not (math.isfinite(slot.low) and math.isfinite(slot.high) and slot.low <= slot.high):
            raise TenetError(f"quantity slot {slot.name!r} has a bad range {slot.low}..{slot.high}")
        slots.append(slot)
    return tuple(slots)
