"""`python -m rssiloc <command> ...`: the same as the `rssiloc` console command."""

from __future__ import annotations

import sys

from rssiloc.services.cli import main

if __name__ == "__main__":
    sys.exit(main())
