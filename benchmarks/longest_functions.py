"""The longest functions of the library and CLI (not a timing: the code-shape figure of the
redesign issue).  Lines = end_lineno − lineno + 1 of every def, docstring included, over the
non-test sources; run it on two commits to compare (``git worktree add /tmp/old REV``).

    python benchmarks/longest_functions.py [ROOT] [--top N]
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGES = ("sim", "cfd", "protocols", "squidctl")


def longest(root: Path, top: int = 12) -> list[tuple[int, str]]:
    rows = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    rows.append((node.end_lineno - node.lineno + 1,
                                 f"{path.relative_to(root)}:{node.lineno} {node.name}"))
    return sorted(rows, reverse=True)[:top]


def main(argv: list[str]) -> None:
    top = 12
    if "--top" in argv:
        i = argv.index("--top")
        top = int(argv[i + 1])
        del argv[i:i + 2]
    root = Path(argv[0]) if argv else Path(__file__).resolve().parents[1]
    for n, where in longest(root, top):
        print(f"{n:5d}  {where}")


if __name__ == "__main__":
    main(sys.argv[1:])
