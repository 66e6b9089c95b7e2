"""A SimResult as the MAVLink 2 stream an ArduPlane and its onboard computer would send, paced or as fast as
possible, optionally written to a tlog (8-byte big-endian UNIX microseconds + frame, the format of MAVProxy).

Components: the autopilot (system 1, component 1) sends HEARTBEAT, SYSTEM_TIME, SYS_STATUS (1 Hz),
GLOBAL_POSITION_INT (5 Hz) and ATTITUDE (10 Hz); the onboard computer (component 191, MAV_COMP_ID_ONBOARD_COMPUTER)
sends its own HEARTBEAT and RSSI_SCAN (1 Hz). Each component has its own encoder object, because a MAVLink sequence
number counts per sending component; both write into the same link.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.simulator import modes
from rssiloc.services.simulator.api import SimResult

SYSID = 1  # the simulated aircraft's MAVLink system id (ingest names the vehicle v1)
INT32_MAX = 2**31 - 1
INT16_MAX = 2**15 - 1
BOOT_OFFSET_MS = 60_000  # the autopilot booted a minute before the flight began (time_boot_ms never starts at 0)
ATTITUDE_EVERY = 1  # physics steps (10 Hz) per ATTITUDE: ArduPlane's default stream rates are 4-10 Hz
BATTERY_FULL_MV, BATTERY_EMPTY_MV, ENDURANCE_S = 16_800, 14_000, 2 * 3600.0  # 4S pack, two-hour endurance


@dataclass(frozen=True)
class Identity:
    """What the stream says about its senders, in the dialect's enums: component ids, HEARTBEAT type/autopilot/
    state, an armed ArduPlane's base mode, the sensors SYS_STATUS reports, and RSSI_SCAN's 24-bit id as bytes 7..9
    of a MAVLink 2 frame."""

    autopilot_comp: int
    onboard_comp: int
    autopilot_type: int
    autopilot_kind: int
    onboard_type: int
    onboard_kind: int
    state_active: int
    state_standby: int
    base_mode_armed: int
    sensors: int
    rssi_scan_id: bytes


def identity(mod: Any | None = None) -> Identity:
    """The senders' Identity from the dialect module `mod` (None: the project's dialect)."""
    m = mod if mod is not None else mavlink_dialect.load()
    return Identity(
        autopilot_comp=m.MAV_COMP_ID_AUTOPILOT1, onboard_comp=m.MAV_COMP_ID_ONBOARD_COMPUTER,
        autopilot_type=m.MAV_TYPE_FIXED_WING, autopilot_kind=m.MAV_AUTOPILOT_ARDUPILOTMEGA,
        onboard_type=m.MAV_TYPE_ONBOARD_CONTROLLER, onboard_kind=m.MAV_AUTOPILOT_INVALID,
        state_active=m.MAV_STATE_ACTIVE, state_standby=m.MAV_STATE_STANDBY,
        # an armed ArduPlane in AUTO
        base_mode_armed=(m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED
                         | m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
                         | m.MAV_MODE_FLAG_SAFETY_ARMED),
        # a fixed-wing autopilot's sensors and controllers, all present, enabled and healthy
        sensors=(m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
                 | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                 | m.MAV_SYS_STATUS_SENSOR_GPS | m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                 | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                 | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                 | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_AHRS),
        rssi_scan_id=int(m.MAVLINK_MSG_ID_RSSI_SCAN).to_bytes(3, "little"),
    )


# event kinds, in the order frames of the same instant go out
HEARTBEAT, SYSTEM_TIME, SYS_STATUS, GPI, ATTITUDE, OBC_HEARTBEAT, RSSI_SCAN = range(7)


def rssi_centi_dbm(rssi_dbm: np.ndarray) -> list[list[int]]:
    """(N, 8) dBm with NaN -> int16 centi-dBm per RSSI_SCAN (INT16_MAX = no reading)."""
    c = np.where(np.isfinite(rssi_dbm), np.round(np.nan_to_num(rssi_dbm) * 100.0), INT16_MAX)
    return np.clip(c, -INT16_MAX - 1, INT16_MAX).astype(np.int64).tolist()


@dataclass
class Schedule:
    """Every frame of a flight: time (UNIX ns), kind and index into that kind's arrays, sorted by time."""

    t_ns: np.ndarray
    kind: np.ndarray
    index: np.ndarray


def schedule(result: SimResult) -> Schedule:
    att = result.attitude
    seconds = att.t_ns[:: round(1.0 / 0.1)]  # 1 Hz instants on the physics clock (0.1 s steps)
    att_idx = np.arange(0, att.t_ns.size, ATTITUDE_EVERY)
    parts = [
        (seconds, HEARTBEAT), (seconds, SYSTEM_TIME), (seconds, SYS_STATUS), (result.fixes.t_ns, GPI),
        (att.t_ns[att_idx], ATTITUDE), (seconds, OBC_HEARTBEAT), (result.scans.t_ns, RSSI_SCAN),
    ]
    t = np.concatenate([p[0] for p in parts])
    kind = np.concatenate([np.full(p[0].size, k) for p, k in zip(parts, [p[1] for p in parts], strict=True)])
    index = np.concatenate([att_idx if k == ATTITUDE else np.arange(p.size) for p, k in parts])
    order = np.lexsort((kind, t))
    return Schedule(t[order], kind[order], index[order])


class Encoders:
    """One MAVLink encoder per sending component of system 1."""

    def __init__(self, autopilot: Any | None = None) -> None:
        dialect = mavlink_dialect.load()
        self.ids = identity(dialect)
        self.autopilot = (autopilot if autopilot is not None
                          else dialect.MAVLink(None, SYSID, self.ids.autopilot_comp))
        self.onboard = dialect.MAVLink(None, SYSID, self.ids.onboard_comp)
        for enc in (self.autopilot, self.onboard):
            enc.WIRE_PROTOCOL_VERSION = "2.0"


def pack(enc: Any, msg: Any) -> bytes:
    """Frame `msg` with `enc`'s system/component and sequence, then advance the sequence (as MAVLink.send does)."""
    buf: bytes = msg.pack(enc)
    enc.seq = (enc.seq + 1) % 256
    enc.total_packets_sent += 1
    enc.total_bytes_sent += len(buf)
    return buf


def frames(result: SimResult, enc: Encoders, onboard_sensor: bool = False) -> Iterator[tuple[int, bytes]]:
    """(UNIX µs, frame bytes) for every frame of the flight, in send order."""
    sch = schedule(result)
    ap, ob, ids = enc.autopilot, enc.onboard, enc.ids
    t0_ns = result.sim_truth.t0_ns
    att, fx, sc = result.attitude, result.fixes, result.scans
    a_roll, a_pitch = att.roll.tolist(), att.pitch.tolist()
    a_yaw = (((att.yaw + math.pi) % (2 * math.pi)) - math.pi).tolist()  # ATTITUDE yaw is -pi..pi
    a_rs, a_ps, a_ys = att.rollspeed.tolist(), att.pitchspeed.tolist(), att.yawspeed.tolist()
    mode = att.mode.tolist()
    airborne = att.airborne.tolist()
    f_lat = np.round(fx.lat * 1e7).astype(np.int64).tolist()
    f_lon = np.round(fx.lon * 1e7).astype(np.int64).tolist()
    f_alt = np.round(fx.alt_m * 1000).astype(np.int64).tolist()
    f_rel = np.round(fx.rel_alt_m * 1000).astype(np.int64).tolist()
    f_v = [np.round(v * 100).astype(np.int64).tolist() for v in (fx.vn, fx.ve, fx.vd)]
    f_hdg = (np.round(fx.heading_deg * 100).astype(np.int64) % 36000).tolist()
    if onboard_sensor:
        n = sc.t_ns.size
        s_lat = s_lon = s_alt = s_rel = [INT32_MAX] * n
    else:
        s_lat = np.round(sc.lat * 1e7).astype(np.int64).tolist()
        s_lon = np.round(sc.lon * 1e7).astype(np.int64).tolist()
        s_alt = np.round(sc.alt_m * 1000).astype(np.int64).tolist()
        s_rel = np.round(sc.rel_alt_m * 1000).astype(np.int64).tolist()
    s_rssi = rssi_centi_dbm(sc.rssi_dbm)
    steps_per_s = 10
    hb_type, hb_base = ids.autopilot_type, ids.base_mode_armed
    if result.scenario.airframe_kind == "multirotor":  # ArduCopter's type, base mode and mode numbers
        hb_type, hb_base = modes.MAV_TYPE_QUADROTOR, modes.base_mode("multirotor", True)
        mode = [modes.reported(m, "multirotor") for m in mode]
    for t_ns, kind, i in zip(sch.t_ns.tolist(), sch.kind.tolist(), sch.index.tolist(), strict=True):
        t_us = t_ns // 1000
        boot_ms = (t_ns - t0_ns) // 1_000_000 + BOOT_OFFSET_MS
        if kind == HEARTBEAT:
            k = i * steps_per_s
            status = ids.state_active if airborne[k] or k < 100 else ids.state_standby  # STANDBY once landed
            msg = ap.heartbeat_encode(hb_type, ids.autopilot_kind, hb_base, mode[k], status)
        elif kind == SYSTEM_TIME:
            msg = ap.system_time_encode(t_us, boot_ms)
        elif kind == SYS_STATUS:
            frac = min(1.0, (t_ns - t0_ns) / 1e9 / ENDURANCE_S)
            mv = int(BATTERY_FULL_MV - (BATTERY_FULL_MV - BATTERY_EMPTY_MV) * frac)
            amps_c = 1200 if airborne[i * steps_per_s] else 150  # cA
            msg = ap.sys_status_encode(ids.sensors, ids.sensors, ids.sensors, 250, mv, amps_c, int(100 * (1 - frac)),
                                       0, 0, 0, 0, 0, 0)
        elif kind == GPI:
            msg = ap.global_position_int_encode(boot_ms, f_lat[i], f_lon[i], f_alt[i], f_rel[i], f_v[0][i],
                                                f_v[1][i], f_v[2][i], f_hdg[i])
        elif kind == ATTITUDE:
            msg = ap.attitude_encode(boot_ms, a_roll[i], a_pitch[i], a_yaw[i], a_rs[i], a_ps[i], a_ys[i])
        elif kind == OBC_HEARTBEAT:
            msg = ob.heartbeat_encode(ids.onboard_type, ids.onboard_kind, 0, 0, ids.state_active)
            yield t_us, pack(ob, msg)
            continue
        else:
            msg = ob.rssi_scan_encode(t_us, s_lat[i], s_lon[i], s_alt[i], s_rel[i], s_rssi[i])
            yield t_us, pack(ob, msg)
            continue
        yield t_us, pack(ap, msg)


@dataclass
class SendStats:
    frames: int = 0
    bytes: int = 0
    scans: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    stopped: bool = False


def send(result: SimResult, write: Callable[[bytes], Any] | None, tlog: BinaryIO | None, enc: Encoders,
         stop: threading.Event, speed: float | None = 1.0, onboard_sensor: bool = False) -> SendStats:
    """Send every frame through `write` (and into `tlog`), paced at `speed` x sim time (None = no pacing);
    returns early, cleanly, when `stop` is set."""
    stats = SendStats()
    wall0 = time.monotonic()
    first_us: int | None = None
    last_us = 0
    for t_us, buf in frames(result, enc, onboard_sensor):
        if first_us is None:
            first_us = t_us
        if speed is not None:
            delay = wall0 + (t_us - first_us) / 1e6 / speed - time.monotonic()
            if delay > 0 and stop.wait(delay):
                stats.stopped = True
                break
        elif stop.is_set():
            stats.stopped = True
            break
        if write is not None:
            write(buf)
        if tlog is not None:
            tlog.write(struct.pack(">Q", t_us) + buf)
        stats.frames += 1
        stats.bytes += len(buf)
        if buf[7:10] == enc.ids.rssi_scan_id:
            stats.scans += 1
        last_us = t_us
    stats.sim_s = 0.0 if first_us is None else (last_us - first_us) / 1e6
    stats.wall_s = time.monotonic() - wall0
    return stats
