"""The package's layout draws the loop: every import points down the layers or sideways, never
up, and no module imports itself back through others, not even from inside a function.

Layers, bottom to top (docs/architecture.md#package-layout): ``core`` (errors, records, profiles,
geometry) → ``robot`` (the robot's model) → ``drivers``, ``balance`` → ``control`` →
``runtime`` (the loop, its roles, the run log) → ``sim``, ``analysis`` → ``experiment``,
``viz`` → ``cli``. A package may import its own layer's other packages only where the table
says so (``SIDEWAYS``).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "balancebot"
LAYERS = {
    "": 0,  # the package itself: its version
    "core": 0,
    "robot": 1,
    "drivers": 2,
    "balance": 2,
    "control": 3,
    "runtime": 4,
    "sim": 5,
    "analysis": 5,
    "experiment": 6,
    "viz": 6,
    "cli": 7,
}
SIDEWAYS: set[tuple[str, str]] = set()  # (importer, imported) packages of one layer


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every balancebot module ``path`` imports, at any depth of the file."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("balancebot")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("balancebot"):
            found |= {f"{node.module}.{a.name}" for a in node.names} | {node.module}
    return found


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}
GRAPH = {
    name: {m for m in imports(path) if m in MODULES and m != name} for name, path in MODULES.items()
}


def package(module: str) -> str:
    """``balancebot.control.admittance`` → ``control``; the package itself → ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_module_sits_in_a_layer() -> None:
    top = [m for m, path in MODULES.items() if m.count(".") == 1 and path.name != "__init__.py"]
    loose = [m for m in MODULES if package(m) not in LAYERS] + top
    assert not loose, f"modules outside the layers: {loose}"


def test_imports_point_down_or_sideways() -> None:
    upward = [
        f"{a} → {b}"
        for a, targets in GRAPH.items()
        for b in targets
        if package(a) != package(b)
        and (
            LAYERS[package(b)] > LAYERS[package(a)]
            or LAYERS[package(b)] == LAYERS[package(a)]
            and (package(a), package(b)) not in SIDEWAYS
        )
    ]  # fmt: skip
    assert not upward, "imports up or sideways:\n" + "\n".join(sorted(upward))


def test_no_import_cycle() -> None:
    """Depth-first search for a back edge over every import (module level and in functions)."""
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done
    cycles: list[str] = []

    def visit(name: str, stack: list[str]) -> None:
        state[name] = 1
        for target in sorted(GRAPH[name]):
            if state.get(target) == 1:
                cycles.append(" → ".join([*stack[stack.index(target) :], target]))
            elif target not in state:
                visit(target, [*stack, target])
        state[name] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_checkouts_cli_py_runs_the_application() -> None:
    """``python cli.py`` from a checkout is the ``balancebot`` command."""
    root = PACKAGE.parent
    done = subprocess.run(
        [sys.executable, "cli.py", "--help"], cwd=root, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "sim" in done.stdout and "Balance assistance" in done.stdout
