"""The radio channel between a ground transmitter and the UAV's receiver, vectorised over receiver positions.

Entry: `received_power_dbm(link, shadow, rng, rx)`; `Link` is one transmitter; powers in dBm, lengths in m.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
C_LIGHT = 299_792_458.0
N_FEATURES = 256  # random Fourier features per field: Gaussian marginals within a few %, cheap to evaluate
CHUNK = 8192  # points per block when evaluating a field (bounds memory at CHUNK x N_FEATURES)


def friis_p0_dbm(pt_dbm: float, gt_dbi: float, gr_dbi: float, freq_hz: float, d0_m: float) -> float:
    """Free-space received power at d0: Pt + Gt + Gr + 20 log10(lambda / (4 pi d0)), dBm."""
    lam = C_LIGHT / freq_hz
    return pt_dbm + gt_dbi + gr_dbi + 20.0 * math.log10(lam / (4.0 * math.pi * d0_m))


@dataclass(frozen=True)
class Link:
    """One transmitter and its propagation environment. Positions in the local frame (m); height above home."""

    channel: int
    x: float
    y: float
    height_m: float
    p0_dbm: float
    n: float
    sigma_db: float
    shadowing_corr_m: float
    fading: str = "rician"  # "rician" | "rayleigh" | "none"
    k_factor: float = 6.0  # linear Rician K (LOS power / scattered power)
    freq_hz: float = 433.1e6
    pt_dbm: float = 10.0
    d0_m: float = 100.0
    nlos_patches: tuple[tuple[float, float, float, float], ...] = field(default=())  # (x, y, radius m, loss dB)
    antenna_pattern: bool = False
    role: str = "target"
    # world-family terms (services/simulator/worlds.py); the defaults leave the channel above unchanged
    shadowing2_sigma_db: float = 0.0  # a second, larger-scale shadowing field (terrain) on top of the first
    shadowing2_corr_m: float = 0.0
    ground_eps_r: float | None = None  # two-ray ground reflection off flat ground of this relative permittivity
    polarisation: str = "v"  # "v" | "h": the reflection coefficient's polarisation (both antennas alike)
    tx_pattern: bool = False  # the transmitter's vertical dipole pattern (null overhead) as well


class ShadowingField:
    """A realisation of zero-mean shadowing with std `sigma_db` and correlation exp(-distance / `corr_m`)."""

    def __init__(self, sigma_db: float, corr_m: float, rng: np.random.Generator,
                 n_features: int = N_FEATURES) -> None:
        self.sigma_db = float(sigma_db)
        g = rng.standard_normal((n_features, 2))
        z = np.abs(rng.standard_normal(n_features))
        self.k = g / (corr_m * np.maximum(z, 1e-12))[:, None]  # (M, 2) rad/m, bivariate Cauchy
        self.phase = rng.uniform(0.0, 2.0 * np.pi, n_features)
        self.scale = self.sigma_db * math.sqrt(2.0 / n_features)

    def __call__(self, x: npt.ArrayLike, y: npt.ArrayLike) -> Array:
        """(N,) x, (N,) y metres -> (N,) shadowing dB."""
        xa = np.asarray(x, dtype=float).ravel()
        ya = np.asarray(y, dtype=float).ravel()
        out = np.empty(xa.size)
        if self.sigma_db == 0.0:
            out[:] = 0.0
            return out
        for i in range(0, xa.size, CHUNK):
            arg = np.outer(xa[i:i + CHUNK], self.k[:, 0]) + np.outer(ya[i:i + CHUNK], self.k[:, 1]) + self.phase
            out[i:i + CHUNK] = np.cos(arg).sum(axis=1) * self.scale
        return out


class SummedField:
    """Two shadowing fields added (independent scales: local clutter and terrain): (N,) x, y m -> (N,) dB."""

    def __init__(self, first: ShadowingField, second: ShadowingField) -> None:
        self.first, self.second = first, second
        self.sigma_db = math.hypot(first.sigma_db, second.sigma_db)

    def __call__(self, x: npt.ArrayLike, y: npt.ArrayLike) -> Array:
        return np.asarray(self.first(x, y) + self.second(x, y), dtype=float)


def shadowing_for(link: Link, rng: np.random.Generator) -> ShadowingField | SummedField:
    """The link's shadowing realisation: its field, plus the second scale's when it has one (drawn after, so a
    link without one draws exactly what it always did)."""
    first = ShadowingField(link.sigma_db, link.shadowing_corr_m, rng)
    if link.shadowing2_sigma_db <= 0.0:
        return first
    return SummedField(first, ShadowingField(link.shadowing2_sigma_db, link.shadowing2_corr_m, rng))


def two_ray_gain_db(link: Link, x: Array, y: Array, h: Array) -> Array:
    """The ground reflection's effect on received power relative to the direct path alone, dB: 20 log10 |1 + G
    (d / d_r) exp(-j k (d_r - d))| with G the Fresnel reflection coefficient of flat ground (relative permittivity
    ground_eps_r, lossless) at the grazing angle, for the link's polarisation. Heights above the ground (home)."""
    assert link.ground_eps_r is not None
    ht = max(link.height_m, 0.05)
    hr = np.maximum(h, 0.05)
    ground = np.hypot(x - link.x, y - link.y)
    d = np.sqrt(ground**2 + (hr - ht) ** 2)
    d_r = np.sqrt(ground**2 + (hr + ht) ** 2)
    sin_psi = (hr + ht) / np.maximum(d_r, 1e-9)
    cos2 = 1.0 - sin_psi**2
    root = np.sqrt(link.ground_eps_r - cos2)
    eps = link.ground_eps_r if link.polarisation == "v" else 1.0
    gamma = (eps * sin_psi - root) / (eps * sin_psi + root)
    k = 2.0 * math.pi * link.freq_hz / C_LIGHT
    field_ratio = 1.0 + gamma * (d / np.maximum(d_r, 1e-9)) * np.exp(-1j * k * (d_r - d))
    return np.asarray(20.0 * np.log10(np.maximum(np.abs(field_ratio), 1e-3)), dtype=float)


def tx_pattern_gain_db(link: Link, x: Array, y: Array, h: Array) -> Array:
    """A vertical half-wave dipole at the transmitter, relative to its peak (<= 0 dB): broadside at the horizon,
    the null overhead (a UAV passing over a ground beacon sees it fade)."""
    ground = np.hypot(x - link.x, y - link.y)
    dz = h - link.height_m
    cos_a = dz / np.maximum(np.hypot(ground, dz), 1e-9)  # angle from the dipole's (vertical) axis
    sin_a = np.sqrt(np.maximum(1.0 - cos_a * cos_a, 1e-6))
    pattern = (np.cos(0.5 * np.pi * cos_a) / sin_a) ** 2
    return np.asarray(10.0 * np.log10(np.maximum(pattern, 1e-3)), dtype=float)


def slant_range_m(link: Link, x: Array, y: Array, h: Array) -> Array:
    """3-D distance (m) from the transmitter antenna to the receiver at (x, y, h above home); flat terrain."""
    return np.sqrt((x - link.x) ** 2 + (y - link.y) ** 2 + (h - link.height_m) ** 2)


def mean_power_dbm(link: Link, d_m: Array) -> Array:
    """Log-distance mean received power at slant range d (m); d is floored at 1 m (near field)."""
    return link.p0_dbm - 10.0 * link.n * np.log10(np.maximum(d_m, 1.0) / link.d0_m)


def nlos_loss_db(link: Link, x: Array, y: Array, edge_m: float = 10.0) -> Array:
    """Excess loss of the NLOS patches at receiver (x, y), with a soft edge `edge_m` wide; overlaps take the max."""
    loss = np.zeros_like(x)
    for px, py, radius, loss_db in link.nlos_patches:
        inside = np.clip((radius - np.hypot(x - px, y - py)) / edge_m + 0.5, 0.0, 1.0)
        np.maximum(loss, inside * loss_db, out=loss)
    return loss


def antenna_gain_db(link: Link, x: Array, y: Array, h: Array, roll: Array, pitch: Array, yaw: Array) -> Array:
    """Gain of a half-wave dipole along the aircraft's body z axis toward the transmitter, relative to its peak
    (<= 0 dB). Level flight sees a distant transmitter near the dipole's broadside; bank tilts the null toward it."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    # body z axis (down) in NED for yaw-pitch-roll (ZYX) Euler angles: third column of R_nb
    zn = cy * sp * cr + sy * sr
    ze = sy * sp * cr - cy * sr
    zd = cp * cr
    dn, de, dd = link.y - y, link.x - x, h - link.height_m  # receiver -> transmitter, NED
    norm = np.sqrt(dn * dn + de * de + dd * dd)
    cos_a = np.clip((zn * dn + ze * de + zd * dd) / np.maximum(norm, 1e-9), -1.0, 1.0)
    sin_a = np.sqrt(np.maximum(1.0 - cos_a * cos_a, 1e-6))
    pattern = (np.cos(0.5 * np.pi * cos_a) / sin_a) ** 2  # dipole power pattern, 1 at broadside
    return np.asarray(10.0 * np.log10(np.maximum(pattern, 1e-3)), dtype=float)  # deep null floored at -30 dB


def fading_db(link: Link, rng: np.random.Generator, shape: tuple[int, ...],
              in_nlos: npt.NDArray[np.bool_] | None = None) -> Array:
    """Fast-fading power gain in dB (unit mean power) per independent read; NLOS reads fade as Rayleigh."""
    if link.fading == "none":
        return np.zeros(shape)
    return fading_of_draws(link, rng.standard_normal(shape), rng.standard_normal(shape), in_nlos)


def fading_of_draws(link: Link, re_n: Array, im_n: Array, in_nlos: npt.NDArray[np.bool_] | None = None) -> Array:
    """`fading_db` from its standard normal draws (the in-phase and quadrature parts, each the reads' shape)."""
    if link.fading == "none":
        return np.zeros(re_n.shape)
    k = 0.0 if link.fading == "rayleigh" else float(link.k_factor)
    kk = np.full(re_n.shape, k)
    if in_nlos is not None:
        kk = np.where(in_nlos, 0.0, kk)
    los = np.sqrt(kk / (kk + 1.0))
    s = np.sqrt(0.5 / (kk + 1.0))
    re = los + s * re_n
    im = s * im_n
    return np.asarray(10.0 * np.log10(np.maximum(re * re + im * im, 1e-12)), dtype=float)


Shadow = ShadowingField | SummedField


@dataclass(frozen=True)
class ReceiverPoses:
    """Where the receiver is at each read: x east, y north (m, local frame), h (m above home), roll, pitch, yaw
    (rad, NED); all shape (N,)."""

    x: Array
    y: Array
    h: Array
    roll: Array
    pitch: Array
    yaw: Array


def received_power_dbm(link: Link, shadow: Shadow, rng: np.random.Generator, rx: ReceiverPoses) -> Array:
    """Power at the receiver input (dBm) at each read pose, shape (N,); the fading drawn from `rng`."""
    p, in_nlos = _slow_power_dbm(link, shadow, rx)
    return np.asarray(p + fading_db(link, rng, rx.x.shape, in_nlos), dtype=float)


def received_power_of_draws(link: Link, shadow: Shadow, re_n: Array, im_n: Array, rx: ReceiverPoses) -> Array:
    """`received_power_dbm` with the fading's normal draws given (re_n, im_n: shape (N,)): the same numbers for
    the same draws, read by read (the live simulator draws them up front and uses them as it flies)."""
    p, in_nlos = _slow_power_dbm(link, shadow, rx)
    return np.asarray(p + fading_of_draws(link, re_n, im_n, in_nlos), dtype=float)


def _slow_power_dbm(link: Link, shadow: Shadow, rx: ReceiverPoses) -> tuple[Array, npt.NDArray[np.bool_] | None]:
    """Path loss, shadowing, NLOS loss and antenna gain (dBm), and which reads are in NLOS (None: no patches)."""
    x, y, h = rx.x, rx.y, rx.h
    p: Array = mean_power_dbm(link, slant_range_m(link, x, y, h)) + shadow(x, y)
    in_nlos: npt.NDArray[np.bool_] | None = None
    if link.nlos_patches:
        loss = nlos_loss_db(link, x, y)
        p = p - loss
        in_nlos = loss > 0.5 * min(patch[3] for patch in link.nlos_patches)
    if link.antenna_pattern:
        p = p + antenna_gain_db(link, x, y, h, rx.roll, rx.pitch, rx.yaw)
    if link.ground_eps_r is not None:
        p = p + two_ray_gain_db(link, x, y, h)
    if link.tx_pattern:
        p = p + tx_pattern_gain_db(link, x, y, h)
    return p, in_nlos
