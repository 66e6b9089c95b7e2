"""Pinned numeric results compared with stated tolerances, never by exact hashes: floats differ in their last bits
across CPUs and BLAS kernels (the exact-hash pins failed on other machines).

A pin is a JSON file under tests/data/pinned/: for each named array its length and a fingerprint (min, max, mean,
and 33 evenly spaced values; labels whole). `RSSILOC_REPIN=1 pytest ...` rewrites the file from the run, on
purpose, in a commit that says why.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

PIN_DIR = Path(__file__).resolve().parent.parent / "data" / "pinned"
POINTS = 33  # evenly spaced values kept of each array: catches a shift anywhere along it, not only in its moments


def fingerprint(values: npt.ArrayLike) -> dict[str, Any]:
    """An array's length, its min / max / mean and POINTS evenly spaced values (flattened; NaN kept as None); a list
    of labels (str or None) is kept whole, compared exactly."""
    if isinstance(values, list | tuple) and all(v is None or isinstance(v, str) for v in values):
        return {"n": len(values), "labels": list(values)}
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        return {"n": 0}
    idx = np.unique(np.linspace(0, a.size - 1, POINTS).round().astype(int))
    finite = a[np.isfinite(a)]

    def num(x: float) -> float | None:
        return float(x) if np.isfinite(x) else None

    return {"n": int(a.size),
            "min": num(finite.min()) if finite.size else None,
            "max": num(finite.max()) if finite.size else None,
            "mean": num(finite.mean()) if finite.size else None,
            "at": [num(v) for v in a[idx]]}


def _close(got: float | None, want: float | None, rtol: float, atol: float) -> bool:
    if got is None or want is None:
        return got is None and want is None
    return abs(got - want) <= atol + rtol * abs(want)


def mismatches(got: Mapping[str, Any], want: Mapping[str, Any], rtol: float, atol: float) -> list[str]:
    """What differs between two fingerprints: lengths exactly, every number within atol + rtol * |want|."""
    out: list[str] = []
    if got.get("n") != want.get("n"):
        return [f"length {got.get('n')} != {want.get('n')}"]
    if "labels" in want:
        return [] if got.get("labels") == want["labels"] else [f"labels {got.get('labels')} != {want['labels']}"]
    for k in ("min", "max", "mean"):
        if k in want and not _close(got.get(k), want[k], rtol, atol):
            out.append(f"{k} {got.get(k)} != {want[k]}")
    for i, (g, w) in enumerate(zip(got.get("at", []), want.get("at", []), strict=True)):
        if not _close(g, w, rtol, atol):
            out.append(f"value {i} {g} != {w}")
    return out


def check_pinned(name: str, arrays: Mapping[str, Any], rtol: float = 1e-6, atol: float = 1e-6,
                 tolerance: Mapping[str, tuple[float, float]] | None = None) -> None:
    """Assert `arrays` match the pin `name` (tests/data/pinned/NAME.json); per-array (rtol, atol) in `tolerance`
    override the defaults. With RSSILOC_REPIN=1 the pin is written from these arrays instead."""
    prints = {k: fingerprint(v) for k, v in arrays.items()}
    path = PIN_DIR / f"{name}.json"
    if os.environ.get("RSSILOC_REPIN") == "1":
        PIN_DIR.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
        return
    want = json.loads(path.read_text())
    assert sorted(prints) == sorted(want), f"{name}: arrays {sorted(prints)} != pinned {sorted(want)}"
    tol = tolerance or {}
    bad = {k: m for k in want if (m := mismatches(prints[k], want[k], *tol.get(k, (rtol, atol))))}
    assert not bad, f"{name} moved beyond its tolerance: {bad}"
