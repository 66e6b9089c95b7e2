"""Print the module map of docs/ARCHITECTURE.md: every module of schemas/ and services/ with the first sentence of
its docstring (tests/contract/test_architecture_doc.py checks that the page names each one).

    .venv/bin/python scripts/module_map.py > /tmp/map.md
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("schemas", "services")


def modules() -> list[Path]:
    """Every hand-written .py under ROOTS (generated code and package markers left out), sorted."""
    out = []
    for root in ROOTS:
        for p in sorted((REPO / root).rglob("*.py")):
            if "_generated" in p.parts or p.name == "__init__.py":
                continue
            out.append(p.relative_to(REPO))
    return out


def summary(path: Path) -> str:
    doc = ast.get_docstring(ast.parse((REPO / path).read_text())) or ""
    first = " ".join(doc.split("\n\n")[0].split())
    cut = first.find(". ")
    return (first[: cut + 1] if cut > 0 else first).replace("|", "\\|")


def main() -> int:
    current = None
    for p in modules():
        folder = str(p.parent)
        if folder != current:
            current = folder
            print(f"\n**{folder}/**\n\n| module | what it is |\n|---|---|")
        print(f"| `{p.name}` | {summary(p)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
