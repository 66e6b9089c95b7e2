"""The sensor's MAVLink side against the real thing: it learns the autopilot's system id, its clock and its fixes
from frames on a UDP link, and the RSSI_SCAN it sends (component 191) is what ingest's own decoder turns into the
readings, with INT16_MAX for a channel without one and INT32_MAX for "no position"."""

from __future__ import annotations

import logging
import socket
from typing import Any

import pytest

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.companion_link import INT16_MAX, MavlinkSide, SideConfig, centi
from rssiloc.services.runtime.mavlink.fix_track import FixTrack
from rssiloc.services.sensor.windows import Scan
from tests.harness import wait_until

T0_US = 1_714_554_000 * 10**6
SYSID = 7


def frame(mav: Any, msg: Any) -> bytes:
    buf = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return buf


def test_centi_db() -> None:
    assert centi((-71.5, None, -0.004, 400.0, -400.0, None, None, None)) == [
        -7150, INT16_MAX, 0, INT16_MAX - 1, -INT16_MAX - 1, INT16_MAX, INT16_MAX, INT16_MAX]


@pytest.mark.timeout(30)
def test_sensor_hears_the_autopilot_and_ingest_reads_its_scans() -> None:
    mod = mavlink_dialect.load()
    ap = mod.MAVLink(None, SYSID, mod.MAV_COMP_ID_AUTOPILOT1)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(5)
    counters, clock, track = Counters(logging.getLogger("test")), SourceClock(), FixTrack()
    side = MavlinkSide(SideConfig(conn=f"udpout:127.0.0.1:{autopilot.getsockname()[1]}", send_scans=True), counters,
                       clock, track)
    try:
        side.heartbeat()  # the router (here: the autopilot) learns the sensor's address from it
        hb, sensor_addr = autopilot.recvfrom(1000)
        assert hb[5:7] == bytes([1, mod.MAV_COMP_ID_ONBOARD_COMPUTER])  # system 1 until the autopilot is heard
        stream = [
            frame(ap, ap.heartbeat_encode(mod.MAV_TYPE_FIXED_WING, mod.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)),
            frame(ap, ap.system_time_encode(T0_US, 60_000)),
            frame(ap, ap.global_position_int_encode(60_000, 408_000_000, 293_000_000, 150_000, 50_000, 0, 0, 0, 0)),
            frame(ap, ap.global_position_int_encode(62_000, 408_010_000, 293_000_000, 150_000, 50_000, 0, 0, 0, 0)),
        ]
        for buf in stream:
            autopilot.sendto(buf, sensor_addr)
        def heard_both() -> bool:
            side.poll()
            return counters["fixes"] >= 2

        wait_until(heard_both, 5, "the autopilot's fixes never arrived")
        assert side.sysid == SYSID and counters["system_times"] == 1 and counters["fixes"] == 2
        assert track.at(T0_US * 1000 + 10**9).lat == pytest.approx(40.8005)  # type: ignore[union-attr]

        scan = Scan(T0_US * 1000 + 10**9, (-71.5, None, -88.0, None, None, None, None, -20.25), 4)
        side.send_scan(scan, None)
        parser = mod.MAVLink(None)
        asked = []  # before the scan: the side asks the autopilot for what has not arrived (ATTITUDE here)
        while True:
            buf, _ = autopilot.recvfrom(1000)
            assert buf[5:7] == bytes([SYSID, mod.MAV_COMP_ID_ONBOARD_COMPUTER])
            msg = parser.decode(bytearray(buf))
            if msg.get_type() == "RSSI_SCAN":
                break
            assert msg.get_type() == "COMMAND_LONG" and msg.command == 511, msg  # SET_MESSAGE_INTERVAL
            asked.append(int(msg.param1))
        assert 30 in asked  # ATTITUDE never arrived: asked for
        decoder = Decoder(Counters(logging.getLogger("ingest")))
        outs = []
        for raw in [*stream, buf]:
            outs += decoder.on_message(parser.decode(bytearray(raw)))
        samples = [m for _k, m in outs if isinstance(m, RssiSample)]
        assert [(s.channel, s.rssi_dbm) for s in samples] == [(0, -71.5), (2, -88.0), (7, -20.25)]
        assert all(s.t_ns == scan.t_ns and s.vehicle == f"v{SYSID}" for s in samples)
        assert samples[0].lat == pytest.approx(40.8005)  # interpolated by ingest between the two fixes
    finally:
        side.close()
        autopilot.close()


@pytest.mark.timeout(30)
def test_signed_frames_pass_ingests_signature_check(tmp_path: Any) -> None:
    from rssiloc.services.ingest.signing import SignatureChecker
    from rssiloc.services.runtime.mavlink.signing_key import load_key

    path = tmp_path / "key"
    path.write_bytes(b"  correct horse battery staple\n")  # a passphrase: the key file both services read
    secret = load_key(path)
    mod = mavlink_dialect.load()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5)
    side = MavlinkSide(SideConfig(conn=f"udpout:127.0.0.1:{sock.getsockname()[1]}", sysid=SYSID, send_scans=True,
                                  secret=secret), Counters(logging.getLogger("t")), SourceClock(), FixTrack())
    try:
        side.heartbeat()
        side.send_scan(Scan(T0_US * 1000, (-70.0, *[None] * 7), 1), None)
        side.send_scan(Scan(T0_US * 1000 + 10**9, (-71.0, *[None] * 7), 1), None)
        frames = [sock.recvfrom(1000)[0] for _ in range(3)]
    finally:
        side.close()
        sock.close()
    checker = SignatureChecker(secret)
    comp = mod.MAV_COMP_ID_ONBOARD_COMPUTER
    assert [checker.check(f, SYSID, comp) for f in frames] == [None, None, None]
    assert checker.check(frames[2], SYSID, comp) == "replayed"
    assert SignatureChecker(bytes(32)).check(frames[1], SYSID, comp) == "bad_signature"
