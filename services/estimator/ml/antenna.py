"""The receiving antenna's gain toward a candidate transmitter, from the aircraft's attitude.

Entry: `dipole_gain_db(...)` (dB relative to broadside, floored at FLOOR_DB), `body_z_ned(roll, pitch, yaw)`.
Units: ENU metres, the axis NED, radians. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.ml.decibel import LN10, ten_log10

Array = npt.NDArray[np.float64]
FLOOR_DB = -15.0  # below this the airframe, not the dipole, sets the gain
FLOOR = 10.0 ** (FLOOR_DB / 10.0)  # the same, as a power ratio


def body_z_ned(roll: Array, pitch: Array, yaw: Array) -> tuple[Array, Array, Array]:
    """The body z (down) axis in NED for ZYX Euler angles (rad), each (N,): the third column of R_nb."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr


def dipole_gain_db(zn: npt.ArrayLike, ze: npt.ArrayLike, zd: npt.ArrayLike, dx: npt.ArrayLike, dy: npt.ArrayLike,
                   dz: npt.ArrayLike, with_gradient: bool = False, dtype: type = np.float64,
                   ) -> tuple[Array, Array | None, Array | None]:
    """Gain (dB, <= 0) of a dipole along (zn, ze, zd) NED toward the transmitter, and optionally its derivative
    with respect to the transmitter's east and north position (dB/m).

    dx, dy: transmitter minus receiver, east and north, m; dz: receiver height above the transmitter, m. Any shapes
    that broadcast (the grid search passes (G, 1) offsets against (1, M) samples). dtype: the working precision;
    float32 is ~5x faster on a grid (the cosine and logarithm dominate) and good to 1e-4 dB, which the grids of the
    starts and of the region use; the fit and the gradient work in float64."""
    if with_gradient and dtype is not np.float64:
        raise ValueError("the gradient is computed in float64 only")
    zn, ze, zd = (np.asarray(v, dtype=dtype) for v in (zn, ze, zd))
    # receiver -> transmitter in NED: north = dy, east = dx, down = receiver height
    dn: npt.NDArray[np.floating] = np.asarray(dy, dtype=dtype)
    de: npt.NDArray[np.floating] = np.asarray(dx, dtype=dtype)
    dd: npt.NDArray[np.floating] = np.asarray(dz, dtype=dtype)
    # written in place into arrays of the broadcast shape: a grid's (B, G) temporaries cost more than their maths
    shape = np.broadcast_shapes(zn.shape, ze.shape, zd.shape, dn.shape, de.shape, dd.shape)
    norm = np.multiply(dn, dn, out=np.empty(shape, dtype=dtype))
    norm += de * de
    norm += dd * dd
    np.sqrt(norm, out=norm)
    inv = np.maximum(norm, 1e-9)
    np.reciprocal(inv, out=inv)
    ca = np.multiply(zn, dn, out=np.empty(shape, dtype=dtype))
    ca += ze * de
    ca += zd * dd
    ca *= inv
    # 1e-6 off the axis: within it the pattern is ~1e-12, floored anyway (and 1 - 1e-9 is 1 in float32)
    np.clip(ca, -1.0 + 1e-6, 1.0 - 1e-6, out=ca)
    s2 = np.multiply(ca, ca)
    np.subtract(1.0, s2, out=s2)
    half = ca * (0.5 * np.pi)
    pattern = np.cos(half)
    pattern *= pattern
    pattern /= s2
    live = pattern > FLOOR  # above the floor: the gain moves with the direction
    np.maximum(pattern, FLOOR, out=pattern)
    gain = ten_log10(pattern)
    if not with_gradient:
        return np.asarray(gain, dtype=float), None, None
    # d gain / d ca = 10/ln10 * d/d ca [2 ln cos(pi/2 ca) - ln(1 - ca^2)]
    dg_dca = np.where(live, 10.0 / LN10 * (-np.pi * np.tan(half) + 2.0 * ca / s2), 0.0)
    # ca = z . u, u = v / |v|: d ca / d v_k = (z_k - ca u_k) / |v|; moving the transmitter east adds to v_east
    dca_de = (ze - ca * de * inv) * inv
    dca_dn = (zn - ca * dn * inv) * inv
    return np.asarray(gain, dtype=float), dg_dca * dca_de, dg_dca * dca_dn
