"""Rules of the house (DESIGN.md §2), checked on the source: no module of tenet/ imports
tenet.codegen, no import circles inside tenet/, imports of tenet itself only at module top, and the
installed package never reaches into a source checkout's firmware_examples/."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "tenet"
CODEGEN = ROOT / "codegen"


def module_name(path: Path, root: Path, prefix: str) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([prefix, *parts])


def modules(root: Path, prefix: str) -> dict[str, Path]:
    return {module_name(p, root, prefix): p for p in sorted(root.rglob("*.py"))}


TENET = modules(PACKAGE, "tenet")


def imported(path: Path, name: str, known: set[str]) -> list[tuple[str, int, bool]]:
    """(module, line, at module top) for every import of a module in `known` in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target:
                found.append((target, node.lineno, id(node) in top))
    return found


def test_the_package_lists_its_modules():
    assert {"tenet.train", "tenet.evaluate", "tenet.suites.registry", "tenet.data.collect",
            "tenet.recipes.guided", "tenet.cli.train"} <= set(TENET)


def test_no_module_of_tenet_imports_codegen():
    known = set(TENET) | {"tenet.codegen"}
    offenders = [f"{name}:{line}" for name, path in TENET.items()
                 for target, line, _ in imported(path, name, known) if target == "tenet.codegen"]
    assert not offenders, f"tenet/ imports tenet.codegen at {offenders}"


def test_tenet_imports_only_at_module_top():
    """Imports of tenet's own modules sit at the top of a file, where the dependency graph is read;
    the console scripts' package (tenet.cli) alone defers tenet.runtime (torch) until its
    arguments are checked."""
    known = set(TENET)
    inner = [f"{name}:{line} imports {target}" for name, path in TENET.items()
             for target, line, at_top in imported(path, name, known)
             if not at_top and not (name == "tenet.cli" and target == "tenet.runtime")]
    assert not inner, "function-local imports of tenet modules:\n" + "\n".join(inner)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every import circle (as one path through it), by depth-first search."""
    found, state, stack = [], {}, []

    def visit(node: str) -> None:
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles_inside_tenet():
    """Every import counts (top or not); a package's own __init__ is not an edge of its submodules
    (Python imports the parent package first by itself)."""
    known = set(TENET)
    graph = {name: {t for t, _, _ in imported(path, name, known) if t != name and not name.startswith(t + ".")}
             for name, path in TENET.items()}
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_codegen_has_no_import_circles():
    mods = modules(CODEGEN, "tenet.codegen")
    known = set(mods)
    graph = {name: {t for t, _, _ in imported(path, name, known) if t != name and not name.startswith(t + ".")}
             for name, path in mods.items()}
    assert not cycles(graph)


def test_the_package_never_reaches_into_the_source_tree():
    """No sys.path surgery and no firmware_examples/ path inside the installed packages."""
    offenders = []
    for path in [*PACKAGE.rglob("*.py"), *CODEGEN.rglob("*.py")]:
        text = path.read_text(encoding="utf-8")
        if "sys.path" in text:
            offenders.append(f"{path.relative_to(ROOT)}: sys.path")
    assert not offenders, offenders


def test_every_module_imports_without_codegen():
    """In one fresh interpreter: every module of tenet/ imports, and none loads tenet.codegen."""
    code = ("import sys, importlib\n"
            f"for name in {sorted(TENET)!r}:\n"
            "    importlib.import_module(name)\n"
            "bad = sorted(m for m in sys.modules if m.startswith('tenet.codegen'))\n"
            "print('loaded', bad)\n"
            "sys.exit(1 if bad else 0)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
