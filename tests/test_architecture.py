"""The house rules, read from the source (AST), so a new import that breaks them fails here:

* ``sim/`` is the ground floor: it imports nothing of ours but itself;
* ``cfd/`` and ``protocols/`` import ``sim/`` and nothing else of ours (not each other);
* no library imports ``squidctl/`` (the CLI sits on top);
* ``squidctl --help`` stays light: the CLI modules import no numba, scipy, numpy or pymavlink
  at module level (inside a command function is fine).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = ("sim", "cfd", "protocols", "squidctl")
ALLOWED = {"sim": {"sim"}, "cfd": {"cfd", "sim"}, "protocols": {"protocols", "sim"},
           "squidctl": set(OURS)}
HEAVY = ("numba", "scipy", "numpy", "pymavlink", "matplotlib")


def _imports(path: Path, top_level_only: bool = False):
    """(line, module) of every import in ``path``; relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = path.parent.relative_to(ROOT).parts
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                yield node.lineno, ".".join(base + ((node.module,) if node.module else ()))
            elif node.module:
                yield node.lineno, node.module


def _files(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", OURS)
def test_imports_follow_the_rooms(package):
    wrong = []
    for path in _files(package):
        for line, module in _imports(path):
            top = module.split(".")[0]
            if top in OURS and top not in ALLOWED[package]:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not wrong, "imports against the rules:\n" + "\n".join(wrong)


def test_the_cli_modules_import_nothing_heavy_at_start_up():
    """The modules ``squidctl --help`` loads: cli.py, _output.py and every group's module
    (the private helpers such as _teleop_live are imported inside commands)."""
    from squidctl.cli import SUBAPPS

    start_up = ["cli", "_output", "__init__"] + [module for module, *_ in SUBAPPS]
    heavy = []
    for path in [ROOT / "squidctl" / f"{name}.py" for name in start_up]:
        for line, module in _imports(path, top_level_only=True):
            if module.split(".")[0] in HEAVY:
                heavy.append(f"{path.relative_to(ROOT)}:{line} imports {module} at start-up")
    assert not heavy, "\n".join(heavy)


def test_the_rule_checker_sees_a_violation(tmp_path, monkeypatch):
    """The checker itself: a protocols module importing cfd is reported."""
    fake = ROOT / "protocols" / "_architecture_probe.py"
    fake.write_text("from cfd import grid\n", encoding="utf-8")
    try:
        with pytest.raises(AssertionError, match="_architecture_probe.py:1 imports cfd"):
            test_imports_follow_the_rooms("protocols")
    finally:
        fake.unlink()


SHARED_OPTIONS = ("--params", "--chart", "--target", "--baud", "--key", "--format")


def _hand_declared_options(source: str) -> list[tuple[int, str]]:
    """(line, name) of every ``typer.Option(..., "--NAME", ...)`` naming a shared option."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "Option"):
            for arg in node.args:
                if isinstance(arg, ast.Constant) and arg.value in SHARED_OPTIONS:
                    found.append((node.lineno, arg.value))
    return found


def test_the_shared_cli_options_are_declared_once():
    """One CLI vocabulary: --params, --chart, --target, --baud, --key, --format come from
    squidctl/_options.py (same name, metavar and help everywhere), never by hand."""
    offenders = [f"{path.name}:{line} {name}"
                 for path in sorted((ROOT / "squidctl").glob("*.py")) if path.name != "_options.py"
                 for line, name in _hand_declared_options(path.read_text())]
    assert not offenders, offenders
    assert _hand_declared_options('import typer\nx = typer.Option(None, "--chart")\n') == [
        (2, "--chart")]
