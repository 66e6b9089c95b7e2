"""The receiving antenna's gain toward a candidate transmitter, from the aircraft's attitude.

A fixed-wing's RSSI receiver usually has a vertical dipole or monopole under the fuselage: its axis is the body z
axis, its null points along it. In level flight a distant transmitter is near the broadside (0 dB); overhead it
falls into the null; a 30-45 deg bank swings the null out of the turn, toward the ground on the outside: on a
loiter, a transmitter inside the circle is seen near broadside and one outside it several dB down, and every turn
of a survey changes the gain toward the transmitter by as much as the path loss over hundreds of metres. With the
attitude (MAVLink ATTITUDE, carried on each RssiSample) that gain is computable for every sample and every
candidate position, and the fit can take it out instead of treating it as shadowing.

Half-wave dipole power pattern: G(a) = (cos(pi/2 cos a) / sin a)^2, a the angle between the axis and the direction
to the transmitter; in dB relative to broadside, floored at FLOOR_DB (a real null is filled by the airframe's
reflections). Frames: local east/north/up metres for positions, NED for the axis; angles in radians.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
LN10 = float(np.log(10.0))
FLOOR_DB = -15.0  # below this the airframe, not the dipole, sets the gain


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
    float32 is ~3x faster (the cosine and logarithm dominate) and good to 1e-4 dB, which the grid search of the
    starting points uses; the fit and the gradient work in float64."""
    if with_gradient and dtype is not np.float64:
        raise ValueError("the gradient is computed in float64 only")
    zn, ze, zd = (np.asarray(v, dtype=dtype) for v in (zn, ze, zd))
    # receiver -> transmitter in NED: north = dy, east = dx, down = receiver height
    dn: npt.NDArray[np.floating] = np.asarray(dy, dtype=dtype)
    de: npt.NDArray[np.floating] = np.asarray(dx, dtype=dtype)
    dd: npt.NDArray[np.floating] = np.asarray(dz, dtype=dtype)
    norm = np.sqrt(dn * dn + de * de + dd * dd)
    inv = 1.0 / np.maximum(norm, 1e-9)
    # 1e-6 off the axis: within it the pattern is ~1e-12, floored anyway (and 1 - 1e-9 is 1 in float32)
    ca = np.clip((zn * dn + ze * de + zd * dd) * inv, -1.0 + 1e-6, 1.0 - 1e-6)
    s2 = 1.0 - ca * ca
    half = 0.5 * np.pi * ca
    pattern = np.cos(half) ** 2 / s2
    gain = 10.0 * np.log10(np.maximum(pattern, 10.0 ** (FLOOR_DB / 10.0)))
    if not with_gradient:
        return np.asarray(gain, dtype=float), None, None
    live = gain > FLOOR_DB
    # d gain / d ca = 10/ln10 * d/d ca [2 ln cos(pi/2 ca) - ln(1 - ca^2)]
    dg_dca = np.where(live, 10.0 / LN10 * (-np.pi * np.tan(half) + 2.0 * ca / s2), 0.0)
    # ca = z . u, u = v / |v|: d ca / d v_k = (z_k - ca u_k) / |v|; moving the transmitter east adds to v_east
    dca_de = (ze - ca * de * inv) * inv
    dca_dn = (zn - ca * dn * inv) * inv
    return gain, dg_dca * dca_de, dg_dca * dca_dn
