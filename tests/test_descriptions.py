"""Checks on the task-description data files (tenet/suites/descriptions/*.json).

The sentences are training and evaluation inputs of the text encoder, so mistakes here are silent
(a duplicate sentence shared by two tasks, a missing wall qualifier) and are caught only by
these checks.
"""

from __future__ import annotations

import json
import re
import string
from collections import defaultdict
from importlib import resources

import pytest

LEVELS = ("l0", "l0_test", "l1", "l2")
MIN_COUNT = {"l0": 10, "l0_test": 5, "l1": 10, "l2": 10}
END_PUNCT = (".", "!", "?")


def _load(name: str) -> dict:
    path = resources.files("tenet.suites").joinpath("descriptions", name)
    return json.loads(path.read_text(encoding="utf-8"))


def _norm(text: str) -> str:
    """Key for duplicate detection: case- and whitespace-insensitive."""
    return re.sub(r"\s+", " ", text).strip().lower()


def _words(text: str) -> int:
    return len(text.split())


@pytest.fixture(scope="module")
def metaworld() -> dict:
    return _load("metaworld.json")


@pytest.fixture(scope="module")
def ml1() -> dict:
    return _load("ml1-pick-place.json")


@pytest.fixture(scope="module")
def mt50_names() -> list[str]:
    from metaworld.env_dict import MT50_V3

    return list(MT50_V3)


# ---------------------------------------------------------------------------- metaworld.json


def test_metaworld_covers_exactly_mt50(metaworld: dict, mt50_names: list[str]) -> None:
    assert metaworld["version"] == 1
    tasks = set(metaworld["tasks"])
    assert len(mt50_names) == 50
    assert tasks - set(mt50_names) == set(), "unknown task names"
    assert set(mt50_names) - tasks == set(), "tasks without descriptions"


def test_metaworld_levels_and_counts(metaworld: dict) -> None:
    short = []
    for task, levels in metaworld["tasks"].items():
        assert set(levels) == set(LEVELS), f"{task}: levels {sorted(levels)}"
        for level in LEVELS:
            if len(levels[level]) < MIN_COUNT[level]:
                short.append(f"{task}/{level}: {len(levels[level])} < {MIN_COUNT[level]}")
    assert not short, "\n".join(short)


def _typed(level: str, s: str) -> bool:
    """A training sentence written the way a user types one (#18 item 4): all lowercase and ending
    in a letter, without a final full stop.  Held-out sentences keep their final punctuation."""
    return level == "l0" and s == s.lower() and s[-1:].isalpha()


def test_metaworld_sentence_form(metaworld: dict) -> None:
    bad = []
    for task, levels in metaworld["tasks"].items():
        for level in LEVELS:
            for s in levels[level]:
                if not isinstance(s, str) or not s or s != s.strip():
                    bad.append(f"{task}/{level}: {s!r}")
                elif not (s.endswith(END_PUNCT) or _typed(level, s)):
                    bad.append(f"{task}/{level}: {s!r}")
                elif "{" in s or "}" in s or "  " in s:
                    bad.append(f"{task}/{level}: stray brace or double space: {s!r}")
    assert not bad, f"{len(bad)} malformed sentences:\n" + "\n".join(bad)


def test_metaworld_no_duplicates_anywhere(metaworld: dict) -> None:
    where: dict[str, list[str]] = defaultdict(list)
    for task, levels in metaworld["tasks"].items():
        for level in LEVELS:
            for s in levels[level]:
                where[_norm(s)].append(f"{task}/{level}")
    dups = {k: v for k, v in where.items() if len(v) > 1}
    assert not dups, f"{len(dups)} duplicated sentences:\n" + "\n".join(
        f"{k!r}: {v}" for k, v in sorted(dups.items())
    )


def test_metaworld_l2_longer_than_l0(metaworld: dict) -> None:
    bad = []
    for task, levels in metaworld["tasks"].items():
        mean_l0 = sum(map(_words, levels["l0"])) / len(levels["l0"])
        mean_l2 = sum(map(_words, levels["l2"])) / len(levels["l2"])
        if not mean_l2 > mean_l0:
            bad.append(f"{task}: l2 {mean_l2:.1f} words <= l0 {mean_l0:.1f} words")
        out_of_range = [s for s in levels["l2"] if not 15 <= _words(s) <= 35]
        bad += [f"{task}/l2: {_words(s)} words (want 15-35): {s!r}" for s in out_of_range]
    assert not bad, "\n".join(bad)


# Near-twin tasks differ only by a qualifier (a wall, a side approach, a top-down press, a
# backward direction); a sentence without it describes the twin instead.
QUALIFIERS = [
    # (regex, tasks whose every sentence must match, twin tasks whose sentences must not match)
    (
        r"\bwall",
        ["reach-wall-v3", "push-wall-v3", "pick-place-wall-v3", "button-press-wall-v3",
         "button-press-topdown-wall-v3"],
        ["reach-v3", "push-v3", "pick-place-v3", "button-press-v3", "button-press-topdown-v3"],
    ),
    (
        r"\bside|sideways|lateral",
        ["plate-slide-side-v3", "plate-slide-back-side-v3", "handle-press-side-v3",
         "handle-pull-side-v3"],
        ["plate-slide-v3", "plate-slide-back-v3", "handle-press-v3", "handle-pull-v3"],
    ),
    (
        r"\btop\b|top-down|topdown|above|overhead|\bdown",
        ["button-press-topdown-v3", "button-press-topdown-wall-v3"],
        ["button-press-v3", "button-press-wall-v3"],
    ),
    (r"\bback", ["push-back-v3"], ["push-v3", "push-wall-v3"]),
]


@pytest.mark.parametrize(
    "pattern,required,forbidden", QUALIFIERS, ids=["wall", "side", "topdown", "back"]
)
def test_metaworld_twin_qualifiers(
    metaworld: dict, pattern: str, required: list[str], forbidden: list[str]
) -> None:
    rx = re.compile(pattern, re.IGNORECASE)
    bad = []
    for task in required:
        for level in LEVELS:
            bad += [f"{task}/{level} lacks /{pattern}/: {s!r}"
                    for s in metaworld["tasks"][task][level] if not rx.search(s)]
    for task in forbidden:
        for level in LEVELS:
            bad += [f"{task}/{level} has /{pattern}/: {s!r}"
                    for s in metaworld["tasks"][task][level] if rx.search(s)]
    assert not bad, "\n".join(bad)


# -------------------------------------------------------------------------- ml1-pick-place.json


def test_ml1_header_and_counts(ml1: dict) -> None:
    assert ml1["version"] == 1
    assert ml1["units"] == "cm"
    assert ml1["placeholders"] == ["x", "y", "z"]
    for level in LEVELS:
        assert len(ml1[level]) >= MIN_COUNT[level], level


def test_ml1_templates_format_cleanly(ml1: dict) -> None:
    bad = []
    where: dict[str, list[str]] = defaultdict(list)
    for level in LEVELS:
        for t in ml1[level]:
            where[_norm(t)].append(level)
            fields = [f for _, f, _, _ in string.Formatter().parse(t) if f is not None]
            if sorted(fields) != ["x", "y", "z"]:
                bad.append(f"{level}: fields {fields} in {t!r}")
                continue
            text = t.format(x=-3.2, y=84.1, z=15.0)
            if "{" in text or "}" in text or not all(v in text for v in ("-3.2", "84.1", "15.0")):
                bad.append(f"{level}: formats badly: {text!r}")
            if text != text.strip() or not text.endswith(END_PUNCT):
                bad.append(f"{level}: not stripped / no final punctuation: {t!r}")
            if level == "l2" and not 15 <= _words(text) <= 35:
                bad.append(f"l2: {_words(text)} words (want 15-35): {t!r}")
    dups = {k: v for k, v in where.items() if len(v) > 1}
    assert not dups, f"duplicated templates: {dups}"
    assert not bad, "\n".join(bad)


def test_ml1_l2_longer_than_l0(ml1: dict) -> None:
    def mean(level: str) -> float:
        return sum(_words(t) for t in ml1[level]) / len(ml1[level])

    assert mean("l2") > mean("l0")


# ------------------------------------------------------------------ everyday sentence sets


def test_shipped_everyday_sets_name_mt50_tasks_outside_mt10(mt50_names: list[str]) -> None:
    from metaworld.env_dict import MT10_V3

    from tenet.sentence_sets import shipped_sets

    names = shipped_sets()
    assert {"mt50-everyday-v", "mt50-everyday-blind", "mt50-everyday-blind2", "mt50-everyday-v2"} <= set(names)
    for name in names:
        data = _load(f"everyday/{name}.json")
        assert data["suite"] == "mt50" and data["about"]
        tasks = data["tasks"]
        assert set(tasks) <= set(mt50_names) - set(MT10_V3), name
        assert all(len(texts) >= 2 and len(set(texts)) == len(texts)
                   and all(isinstance(s, str) and s.strip() == s and s for s in texts)
                   for texts in tasks.values()), name
