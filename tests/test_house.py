"""The house rules a newcomer relies on (docs/architecture.md): small call surfaces, no import
circles, library code that never imports a command module, and a repository that cites its own
files rather than documents and trackers a clone does not contain."""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("baker", "meshing", "plugin")
MAX_LINES = 80
MAX_PARAMS = 8
# A function may be longer or wider where a comment right above it (among its decorators, or on
# its `def` line) says why: `# long: <reason>` or `# wide: <reason>` (Numba's rules are one).
EXCUSE = re.compile(r"#\s*(long|wide):\s*\S")


def _sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _excused(lines: list[str], node: ast.FunctionDef, kind: str) -> bool:
    first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
    above = lines[
        max(0, first - 4) : node.lineno
    ]  # up to three comment lines above the first decorator
    return any((m := EXCUSE.search(text)) and m.group(1) == kind for text in above)


def _functions(path: Path):
    text = path.read_text()
    lines = text.splitlines()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield lines, node


def test_no_function_is_over_80_lines_or_8_parameters():
    too_long, too_wide = [], []
    for path in _sources():
        for lines, fn in _functions(path):
            where = f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}"
            n_lines = fn.end_lineno - fn.lineno + 1
            a = fn.args
            n_params = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
            n_params -= bool(a.args) and a.args[0].arg in ("self", "cls")
            if n_lines > MAX_LINES and not _excused(lines, fn, "long"):
                too_long.append(f"{where}: {n_lines} lines")
            if n_params > MAX_PARAMS and not _excused(lines, fn, "wide"):
                too_wide.append(f"{where}: {n_params} parameters")
    assert not too_long and not too_wide, "\n".join(too_long + too_wide)


def _imports() -> dict[str, set[str]]:
    """Each of our modules -> the modules of ours it imports, anywhere in the file (a function's
    lazy import closes a circle as surely as one at the top)."""
    ours = {_module_name(p): p for p in _sources()}
    graph: dict[str, set[str]] = {}
    for name, path in ours.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            deps |= {t for t in targets if t in ours and t != name}
        # A package's own __init__ is not a dependency edge of its submodules' circles.
        graph[name] = {d for d in deps if not name.startswith(d + ".")}
    return graph


def test_no_import_circles():
    graph = _imports()
    circles = set()

    def visit(node: str, stack: list[str]) -> None:
        for dep in graph[node]:
            if dep in stack:
                circle = stack[stack.index(dep) :]
                i = circle.index(min(circle))
                circles.add(" -> ".join(circle[i:] + circle[:i] + [min(circle)]))
            elif len(stack) < 12:
                visit(dep, [*stack, dep])

    for name in graph:
        visit(name, [name])
    assert not circles, "\n".join(sorted(circles))


def test_library_code_never_imports_a_command_module():
    # plugin/cli/ is the `capilla` command; plugin/farm/__main__.py is a wedge task's child
    # process, whose whole job is to run that command.
    entry_points = {"plugin.farm.__main__"}
    offenders = [
        f"{name} imports {dep}"
        for name, deps in _imports().items()
        if not name.startswith("plugin.cli") and name not in entry_points
        for dep in deps
        if dep == "plugin.cli" or dep.startswith("plugin.cli.")
    ]
    assert not offenders, "\n".join(offenders)


def _tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    binary = {".png", ".npz", ".vdb", ".ply", ".obj", ".stl", ".zip", ".usdc", ".jsonl"}
    return [ROOT / f for f in out.splitlines() if Path(f).suffix not in binary]


def test_the_repository_cites_only_its_own_files():
    # Built from pieces so that this file does not match itself.
    design = re.compile("DESIGN" + r"\.md")
    tracker = re.compile(r"\b[Ii]ssues?\s+#?\d+")
    found = []
    for path in _tracked_text_files():
        if not path.is_file():
            continue
        for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if design.search(line) or tracker.search(line):
                found.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()[:90]}")
    assert not found, "\n".join(found)
