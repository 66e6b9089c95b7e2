"""Write `schemas/<Message>.schema.json` from the Structs (run by `make schemas`; a contract test checks drift)."""

from __future__ import annotations

import json
from pathlib import Path

from rssiloc.schemas.messages import MESSAGES
from rssiloc.schemas.validation import jsonschema_of

SCHEMA_DIR = Path(__file__).resolve().parent


def schema_path(cls: type) -> Path:
    return SCHEMA_DIR / f"{cls.__name__}.schema.json"


def render(cls: type) -> str:
    return json.dumps(jsonschema_of(cls), indent=2) + "\n"


def main() -> None:
    for cls in MESSAGES:
        schema_path(cls).write_text(render(cls))
        print(schema_path(cls))


if __name__ == "__main__":
    main()
