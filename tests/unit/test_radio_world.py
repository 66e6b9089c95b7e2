"""The radio world around an outside autopilot (services/simulator/radio_world.py, follow.py): the simulator's own
world for the seed, read at positions it is given, deterministic, and as strong as the channel says."""

from __future__ import annotations

import math

import numpy as np

from rssiloc.services.simulator.channel import ReceiverPoses, _slow_power_dbm, shadowing_for
from rssiloc.services.simulator.follow import links_truth, truth_document
from rssiloc.services.simulator.live import LiveFlight
from rssiloc.services.simulator.radio_world import RadioWorld
from rssiloc.services.simulator.scenarios import Streams, build


def reports_at(world: RadioWorld, lat: float, lon: float, n: int, h_m: float = 40.0) -> np.ndarray:
    out = [world.read(lat, lon, h_m, 0.0, 0.0, 0.0) for _ in range(n * world.per_window)]
    got = [r for r in out if r is not None]
    assert len(got) == n
    return np.array(got)


def test_the_transmitters_are_the_simulators_own_for_the_seed() -> None:
    for seed in (0, 3):
        world = RadioWorld(build("afar", seed), seed)
        sim = LiveFlight("afar", seed).truth
        ours = [(t.channel, t.lat, t.lon) for t in (lt.message() for lt in links_truth(world))]
        assert ours == [(t.channel, t.lat, t.lon) for t in sim.transmitters]
        doc = truth_document(world, seed, 1, "tcp:x")
        assert doc["transmitters"][0]["lat"] == sim.transmitters[0].lat and doc["beacon"]["channel"] == 7


def test_a_window_reports_once_per_read_hz_times_window_s_reads() -> None:
    world = RadioWorld(build("afar", 0), 0)
    out = [world.read(35.7274, -78.696, 40.0, 0.0, 0.0, 0.0) for _ in range(3 * world.per_window)]
    closed = [i for i, r in enumerate(out) if r is not None]
    assert closed == [world.per_window * k - 1 for k in (1, 2, 3)] and world.windows == 3
    report = out[closed[0]]
    assert report is not None and report.shape == (8,)
    assert [c for c in range(8) if math.isfinite(report[c])] == world.used == [0, 7]


def test_the_same_positions_give_the_same_readings() -> None:
    a = reports_at(RadioWorld(build("afar", 2), 2), 35.7280, -78.6950, 5)
    b = reports_at(RadioWorld(build("afar", 2), 2), 35.7280, -78.6950, 5)
    np.testing.assert_array_equal(a, b)


def test_each_place_reads_what_the_channel_has_there() -> None:
    """The window maxima at a place against the channel's slow power there (path loss, the seed's shadowing field,
    NLOS, the level aircraft's dipole), evaluated directly: fading's window maximum sits a few dB above it."""
    sc = build("afar", 0)
    world = RadioWorld(sc, 0)
    link = sc.targets[0]
    shadow = shadowing_for(link, Streams.from_seed(0).shadowing)  # the first field the seed draws: the target's
    for dx, dy in ((-60.0, 0.0), (-200.0, 50.0), (-300.0, -150.0)):
        x, y = link.x + dx, link.y + dy
        lat, lon = world.frame.to_geodetic([x], [y])
        got = reports_at(world, float(lat[0]), float(lon[0]), 20)[:, link.channel]
        zero = np.zeros(1)
        level = ReceiverPoses(x=np.array([x]), y=np.array([y]), h=np.array([40.0]), roll=zero, pitch=zero, yaw=zero)
        slow, _nlos = _slow_power_dbm(link, shadow, level)
        assert slow[0] - 3.0 <= np.nanmedian(got) <= slow[0] + 8.0, (dx, dy, np.nanmedian(got), slow[0])


class _Side:
    """The companion link's part the follower uses: attitudes and the scans sent."""

    def __init__(self) -> None:
        from rssiloc.services.runtime.mavlink.attitude_track import AttitudeTrack

        self.attitudes = AttitudeTrack()
        self.sent: list[int] = []

    def send_scan(self, scan: object, _fix: object) -> None:
        self.sent.append(scan.t_ns)  # type: ignore[attr-defined]


def test_a_fix_dated_a_year_ahead_costs_one_step_not_a_year_of_reads() -> None:
    from rssiloc.services.runtime.mavlink.fix_track import Fix, FixTrack
    from rssiloc.services.simulator.follow import Follower

    world = RadioWorld(build("afar", 0), 0)
    track, side = FixTrack(), _Side()
    follower = Follower(world, side, track)  # type: ignore[arg-type]
    t0 = 1_798_000_000 * 10**9
    for i in range(21):  # 4 s of 5 Hz fixes, stepped as they come (the service's loop)
        track.add(Fix(t0 + i * 200_000_000, 35.7274, -78.696, 140.0, 40.0))
        follower.step()
    assert follower.reads == 41 and len(side.sent) == 4 and follower.start_ns == t0
    track.add(Fix(t0 + 365 * 86_400 * 10**9, 35.7274, -78.696, 140.0, 40.0))  # one wild fix
    follower.step()  # returns at once: the gap is skipped, not read through at 10 Hz
    assert follower.reads_without_position <= 2
    for i in range(21, 40):  # the genuine stream goes on: a new timeline, followed again
        track.add(Fix(t0 + i * 200_000_000, 35.7274, -78.696, 140.0, 40.0))
        follower.step()
    assert follower.reads > 42 and follower.next_ns is not None and follower.next_ns < t0 + 10 * 10**9
