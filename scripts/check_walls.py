"""The house's size rule for services/ (CONTRIBUTING.md): no `__main__.py` over MAX_MAIN_LINES lines, no function
over MAX_FUNCTION_LINES lines (its `def` to its last line) or MAX_PARAMETERS parameters (self and cls not counted).
Generated code is exempt. Prints each offender as path:line and exits 1 if there is any; `make lint` runs it."""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

MAX_MAIN_LINES = 200
MAX_FUNCTION_LINES = 60
MAX_PARAMETERS = 8
EXEMPT = ("_generated",)  # pymavlink's generator writes these; they are not ours to cut


def parameter_count(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Parameters a caller can pass (positional, keyword-only, *args and **kwargs each one), self and cls not
    counted."""
    a = fn.args
    names = [p.arg for p in (*a.posonlyargs, *a.args)]
    bound = 1 if names and names[0] in ("self", "cls") else 0
    return len(names) - bound + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)


def offences(path: Path, text: str) -> Iterator[str]:
    """Each breach of the rule in one file, as 'path:line what'."""
    lines = text.count("\n") + 1
    if path.name == "__main__.py" and lines > MAX_MAIN_LINES:
        yield f"{path}:1 __main__.py has {lines} lines (at most {MAX_MAIN_LINES})"
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        length = (node.end_lineno or node.lineno) - node.lineno + 1
        if length > MAX_FUNCTION_LINES:
            yield f"{path}:{node.lineno} {node.name} has {length} lines (at most {MAX_FUNCTION_LINES})"
        params = parameter_count(node)
        if params > MAX_PARAMETERS:
            yield f"{path}:{node.lineno} {node.name} takes {params} parameters (at most {MAX_PARAMETERS})"


def main(roots: list[str]) -> int:
    found = [o for root in roots for p in sorted(Path(root).rglob("*.py"))
             if not any(part in EXEMPT for part in p.parts) for o in offences(p, p.read_text(encoding="utf-8"))]
    for line in found:
        print(line)
    if found:
        print(f"check_walls: {len(found)} breaches of the size rule (scripts/check_walls.py)", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["services"]))
