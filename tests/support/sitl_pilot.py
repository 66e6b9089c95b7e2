"""The pilot of a SITL flight, on SERIAL0 as a ground station (system 255): asks for the streams it watches, waits
for ArduPilot to accept arming (GPS fix and EKF ready: ArduPilot refuses before), switches modes, takes off, and
reports what ArduPilot says (STATUSTEXT, COMMAND_ACK, FENCE_STATUS). Every wait is on ArduPilot's own stream, with
a bound in wall seconds that fails the test with what was heard."""

from __future__ import annotations

import time
from collections import deque
from typing import Any

from pymavlink import mavutil

GCS_SYSID, GCS_COMPID = 255, 190
COPTER_MODES = {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
PLANE_MODES = {"MANUAL": 0, "FBWA": 5, "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15}


class Pilot:
    def __init__(self, port: int, timeout_s: float = 60.0, plane: bool = False) -> None:
        self.plane = plane
        self.modes = PLANE_MODES if plane else COPTER_MODES
        self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=GCS_SYSID,
                                            source_component=GCS_COMPID, autoreconnect=True)
        self.texts: deque[str] = deque(maxlen=50)
        self.acks: list[tuple[int, int]] = []  # (command, result) of every COMMAND_ACK heard
        self.last: dict[str, Any] = {}
        self.silent = False  # True: no more heartbeats (the ground station's link lost), the link still read
        self._next_hb = 0.0
        hb = self.m.wait_heartbeat(timeout=timeout_s)
        if hb is None:
            raise AssertionError(f"no HEARTBEAT from SITL on {port} in {timeout_s} s")
        self.target = (int(hb.get_srcSystem()), int(hb.get_srcComponent()))
        for mid, hz in ((33, 5.0), (1, 1.0), (162, 1.0), (24, 1.0)):  # GPI, SYS_STATUS, FENCE_STATUS, GPS_RAW_INT
            self.command(511, mid, 1e6 / hz, wait=False)

    # -- the link --------------------------------------------------------------------------------------------
    def pump(self, wait_s: float = 0.05) -> None:
        """Read what arrived (up to wait_s for the first), heartbeat at 1 Hz."""
        now = time.monotonic()
        if now >= self._next_hb and not self.silent:
            self._next_hb = now + 1.0
            self.m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = self.m.recv_match(blocking=True, timeout=wait_s)
        while msg is not None:
            kind = msg.get_type()
            if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target and kind != "BAD_DATA":
                msg = self.m.recv_match(blocking=False)  # ArduPilot routes other components' frames here too
                continue
            self.last[kind] = msg
            if kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind == "COMMAND_ACK":
                self.acks.append((int(msg.command), int(msg.result)))
            msg = self.m.recv_match(blocking=False)

    def until(self, predicate: Any, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f"SITL: {what} not seen in {timeout_s} s; ArduPilot said {list(self.texts)}")
            self.pump()

    def command(self, cmd: int, *params: float, wait: bool = True, timeout_s: float = 10.0) -> int | None:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK result (None without `wait`)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        n = len(self.acks)
        self.m.mav.command_long_send(*self.target, cmd, 0, *p)
        if not wait:
            return None
        self.until(lambda: any(c == cmd for c, _r in self.acks[n:]), timeout_s, f"COMMAND_ACK of {cmd}")
        return next(r for c, r in self.acks[n:] if c == cmd)

    # -- flying ----------------------------------------------------------------------------------------------
    @property
    def mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else int(hb.custom_mode)

    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def rel_alt_m(self) -> float:
        gpi = self.last.get("GLOBAL_POSITION_INT")
        return -1e9 if gpi is None else gpi.relative_alt / 1000.0

    def set_mode(self, name: str, timeout_s: float = 20.0) -> None:
        """MAV_CMD_DO_SET_MODE, asked again each second until the HEARTBEAT shows the mode."""
        number = self.modes[name]
        end = time.monotonic() + timeout_s
        while self.mode != number:
            if time.monotonic() > end:
                raise AssertionError(f"SITL: mode {name} not taken in {timeout_s} s; ArduPilot said {list(self.texts)}")
            self.command(176, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, wait=False)
            self._pause(1.0, lambda: self.mode == number)

    def arm_and_take_off(self, alt_m: float, timeout_s: float = 120.0) -> None:
        """Copter: see arm_and_take_off_copter; plane: TAKEOFF mode to alt_m (TKOFF_ALT), armed, then GUIDED."""
        if self.plane:
            self.plane_take_off(alt_m, timeout_s)
        else:
            self.copter_take_off(alt_m, timeout_s)

    def plane_take_off(self, alt_m: float, timeout_s: float) -> None:
        """ArduPlane's TAKEOFF mode climbs out to TKOFF_ALT on its own and loiters; then GUIDED."""
        from rssiloc.services.runtime.geo.fence_upload import FenceLink

        FenceLink(self.m, *self.target).set_param("TKOFF_ALT", alt_m)
        end = time.monotonic() + timeout_s
        self.set_mode("TAKEOFF", timeout_s)
        while not self.armed:
            if time.monotonic() > end:
                raise AssertionError(f"SITL plane would not arm in {timeout_s} s; ArduPilot said {list(self.texts)}")
            if self.command(400, 1.0) != 0:
                self._pause(1.0)
        self.until(lambda: self.rel_alt_m >= 0.9 * alt_m, max(1.0, end - time.monotonic()), f"{alt_m} m")
        self.set_mode("GUIDED", timeout_s)

    def copter_take_off(self, alt_m: float, timeout_s: float = 120.0) -> None:
        """Arm (asked again while ArduPilot refuses: GPS and EKF not ready yet), GUIDED, take off to alt_m. Asked
        in that order because ArduPilot re-reads its mode switch until the EKF settles (a GUIDED set earlier was
        seen reverting to STABILIZE) and disarms a copter that has not taken off within DISARM_DELAY."""
        end = time.monotonic() + timeout_s
        while self.rel_alt_m < 0.9 * alt_m:
            if time.monotonic() > end:
                raise AssertionError(f"SITL: not at {alt_m} m in {timeout_s} s (armed {self.armed}, mode "
                                     f"{self.mode}); ArduPilot said {list(self.texts)}")
            if not self.armed:
                if self.command(400, 1.0) != 0:  # MAV_CMD_COMPONENT_ARM_DISARM refused: not ready yet
                    self._pause(1.0)
                    continue
                self.until(lambda: self.armed, 10.0, "armed")
            self.set_mode("GUIDED", max(1.0, end - time.monotonic()))
            if self.rel_alt_m < 1.0 and self.command(22, 0, 0, 0, 0, 0, 0, alt_m) != 0:  # MAV_CMD_NAV_TAKEOFF
                self._pause(1.0)
                continue
            self._pause(1.0, lambda: self.rel_alt_m >= 0.9 * alt_m)

    def _pause(self, wall_s: float, done: Any = None) -> None:
        """Pump the link for wall_s (less once `done()`)."""
        end = time.monotonic() + wall_s
        while time.monotonic() < end and not (done is not None and done()):
            self.pump()

    def close(self) -> None:
        self.m.close()
