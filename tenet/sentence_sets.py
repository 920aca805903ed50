"""Sets of a user's own sentences for `tenet-eval --sentences`: each sentence scored on its own,
so a user learns which of their phrasings produce the right policy, not only a mean.

A set is a JSON file, either a plain object {task: [sentence, ...]} or {"tasks": {...}} with optional
"about" and "suite" fields; the project's own sets (everyday phrasings written by people who did not
see the training sentences) ship in tenet/suites/descriptions/everyday/ and are named without a path,
e.g. `--sentences mt50-everyday-blind`.  The file is read as data, never trusted for its size.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from tenet.errors import TenetError
from tenet.text import check_instruction

MAX_BYTES = 1 << 20
"""A sentence set larger than this is refused before it is read (a set is a few hundred sentences)."""
MAX_SENTENCES = 5000
SHIPPED_DIR = ("descriptions", "everyday")


def shipped_sets() -> list[str]:
    """Names of the sentence sets shipped with the package."""
    folder = resources.files("tenet.suites").joinpath(*SHIPPED_DIR)
    return sorted(p.name[: -len(".json")] for p in folder.iterdir() if p.name.endswith(".json"))


def _read(name_or_path: str) -> tuple[str, bytes]:
    if name_or_path in shipped_sets():
        path = resources.files("tenet.suites").joinpath(*SHIPPED_DIR, name_or_path + ".json")
        return name_or_path, path.read_bytes()
    path = Path(name_or_path)
    if not path.exists():
        raise TenetError(f"--sentences: no file '{path}' and no shipped set of that name "
                         f"(shipped: {', '.join(shipped_sets())})")
    if not path.is_file():
        raise TenetError(f"--sentences: '{path}' is not a regular file")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise TenetError(f"--sentences: '{path}' is {size} bytes, more than a sentence set's {MAX_BYTES}")
    try:
        return str(path), path.read_bytes()
    except OSError as exc:
        raise TenetError(f"--sentences: cannot read '{path}': {exc.strerror}") from None


def load_sentence_set(name_or_path: str, suite) -> dict[str, list[str]]:
    """{task: [sentences]} of a set, every task one of `suite`'s and every sentence valid text;
    TenetError with a one-line reason otherwise."""
    where, raw = _read(name_or_path)
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TenetError(f"--sentences: '{where}' is not UTF-8 JSON ({exc.__class__.__name__}: "
                         f"{str(exc).splitlines()[0]})") from None
    if isinstance(data, dict) and "tasks" in data:
        if data.get("suite") not in (None, suite.name):
            raise TenetError(f"--sentences: '{where}' is a set for suite {data['suite']!r}, "
                             f"the checkpoint is evaluated on {suite.name!r}")
        data = data["tasks"]
    if not isinstance(data, dict) or not data:
        raise TenetError(f"--sentences: '{where}' must map task names to lists of sentences")
    sets: dict[str, list[str]] = {}
    count = 0
    for task, sentences in data.items():
        try:
            suite.check_task(task)
        except TenetError as exc:
            raise TenetError(f"--sentences: {exc} in '{where}'") from None
        if not isinstance(sentences, list) or not sentences or not all(isinstance(s, str) for s in sentences):
            raise TenetError(f"--sentences: task '{task}' in '{where}' needs a non-empty list of sentences")
        try:
            sets[task] = [check_instruction(s) for s in sentences]
        except TenetError as exc:
            raise TenetError(f"--sentences: task '{task}' in '{where}': {exc}") from None
        count += len(sentences)
        if count > MAX_SENTENCES:
            raise TenetError(f"--sentences: '{where}' holds more than {MAX_SENTENCES} sentences")
    return sets
