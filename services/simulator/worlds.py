"""Radio worlds drawn per seed from named families: the same flight (scenario and seed fix the aircraft, the plan and
the transmitter's place) in channels this project's estimator does not assume, so a method is judged on worlds it
was not built for. `--world FAMILY` on `rssiloc simulate`, `bench_search --worlds`, `bench_accuracy --worlds`.

Entry: `draw(family, seed, area)` -> `World`, `world_link`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rssiloc.services.simulator.channel import Link

FAMILIES = ("log-distance", "two-scale", "nlos", "two-ray", "patterns", "receiver", "outside", "dropout", "mixed")
TERMS = ("two-scale", "nlos", "two-ray", "patterns", "receiver", "outside", "dropout")  # what mixed may add
WORLD_STREAM = 6  # the SeedSequence child of the world's draws (scenarios.Streams uses children 0-5)


@dataclass(frozen=True)
class World:
    """One world's channel: the family, the log-distance base, and each term's parameters (None / 0: absent)."""

    family: str
    n: float
    sigma_db: float
    corr_m: float
    sigma2_db: float = 0.0
    corr2_m: float = 0.0
    nlos: tuple[tuple[float, float, float, float], ...] = ()  # patches (x, y, radius m, loss dB), local frame
    ground_eps_r: float | None = None
    polarisation: str = "v"
    tx_height_m: float | None = None
    rx_pattern: bool = False
    tx_pattern: bool = False
    agc_threshold_dbm: float | None = None
    agc_step_db: float = 0.0
    ceiling_dbm: float | None = None
    step_db: float | None = None
    outside_m: float = 0.0
    dropout_fraction: float = 0.0
    dropout_burst_s: float = 5.0
    dropout_seed: int = 0

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["nlos"] = [list(p) for p in self.nlos]
        return d


def world_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(WORLD_STREAM + 1)[WORLD_STREAM])


def draw(family: str, seed: int, area: tuple[float, float, float]) -> World:
    """The world of `family` for `seed`; `area` (centre x, y, half side m) is where NLOS patches may lie."""
    if family not in FAMILIES:
        raise ValueError(f"unknown world family {family!r}; choose from {', '.join(FAMILIES)}")
    rng = world_rng(seed)
    if family == "mixed":
        base = World("mixed", float(rng.uniform(1.8, 3.2)), float(rng.uniform(1.0, 6.0)), float(rng.uniform(15, 60)))
        terms = [t for t in TERMS if rng.random() < 0.5]
    else:
        given = {"log-distance": World(family, float(rng.uniform(1.6, 3.5)), 2.0, 20.0),
                "two-scale": World(family, float(rng.uniform(2.0, 3.0)), 6.0, 40.0),
                "nlos": World(family, 2.5, 4.0, 25.0)}.get(family)
        # the other families' base: the four AERPAW AFAR runs' measured n 1.93-2.27, 1.5 dB over 20 m (afar-twin)
        base = given or World(family, float(rng.uniform(1.9, 2.3)), 1.5, 20.0)
        terms = [family] if family in TERMS else []
    return _with_terms(base, terms, rng, area)


def _with_terms(w: World, terms: list[str], rng: np.random.Generator, area: tuple[float, float, float]) -> World:
    r = dataclasses.replace
    for term in terms:  # in TERMS order, each drawing its own parameters
        if term == "two-scale":
            w = r(w, sigma2_db=3.0, corr2_m=150.0)
        elif term == "nlos":
            cx, cy, half = area
            w = r(w, nlos=tuple((float(cx + rng.uniform(-half, half)), float(cy + rng.uniform(-half, half)),
                                 float(rng.uniform(25.0, 70.0)), float(rng.uniform(8.0, 18.0)))
                                for _ in range(int(rng.integers(3, 9)))))
        elif term == "two-ray":
            w = r(w, ground_eps_r=float(rng.uniform(4.0, 30.0)), polarisation=str(rng.choice(["v", "h"])),
                  tx_height_m=float(rng.uniform(0.5, 3.0)))
        elif term == "patterns":
            w = r(w, rx_pattern=True, tx_pattern=True)
        elif term == "receiver":
            w = r(w, agc_threshold_dbm=float(rng.uniform(-70.0, -50.0)),
                  agc_step_db=float(rng.choice([-1.0, 1.0]) * rng.uniform(3.0, 8.0)),
                  ceiling_dbm=float(rng.uniform(-55.0, -40.0)), step_db=float(rng.choice([1.0, 2.0])))
        elif term == "outside":
            w = r(w, outside_m=float(rng.uniform(30.0, 150.0)))
        elif term == "dropout":
            w = r(w, dropout_fraction=float(rng.uniform(0.1, 0.4)), dropout_burst_s=float(rng.uniform(3.0, 20.0)),
                  dropout_seed=int(rng.integers(2**31)))
    return w


def world_link(link: Link, w: World) -> Link:
    """`link` in world `w`: the base path loss and shadowing replaced, the world's terms added."""
    return dataclasses.replace(
        link, n=w.n, sigma_db=w.sigma_db, shadowing_corr_m=w.corr_m, shadowing2_sigma_db=w.sigma2_db,
        shadowing2_corr_m=w.corr2_m, nlos_patches=w.nlos, ground_eps_r=w.ground_eps_r, polarisation=w.polarisation,
        height_m=link.height_m if w.tx_height_m is None else w.tx_height_m,
        antenna_pattern=link.antenna_pattern or w.rx_pattern, tx_pattern=w.tx_pattern)


def pushed_outside(x: float, y: float, box: tuple[float, float, float, float], outside_m: float) -> tuple[float, float]:
    """(x, y) moved straight away from the box's centre until it lies `outside_m` beyond the box's edge, m."""
    x0, y0, x1, y1 = box
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    dx, dy = x - cx, y - cy
    if math.hypot(dx, dy) < 1e-6:
        dx, dy = 1.0, 0.0
    # the ray from the centre leaves the box at scale s (the smallest over the two axes)
    s = min((x1 - cx) / abs(dx) if dx else math.inf, (y1 - cy) / abs(dy) if dy else math.inf)
    norm = math.hypot(dx, dy)
    edge_x, edge_y = cx + dx * s, cy + dy * s
    return edge_x + dx / norm * outside_m, edge_y + dy / norm * outside_m
