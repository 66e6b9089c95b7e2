"""The planner's strategy (services/planner/strategy.py) on closed-form cases: informative paths win, the fence and
the airframe's limits hold, found channels are left, exploration before any estimate, determinism; the baselines."""

from __future__ import annotations

import dataclasses
import math

import msgspec
import numpy as np
import pytest

from rssiloc.schemas.messages import RegionPlace, Waypoint
from rssiloc.services.estimator.ml import COVERAGE_INFLATION
from rssiloc.services.planner import candidates as cand
from rssiloc.services.planner import posterior, safety, strategy
from rssiloc.services.planner.baselines import STEP_M, HillClimb
from rssiloc.services.planner.search_state import ChannelView, SampleTrack, SearchState
from rssiloc.services.runtime.airframes import FIXED_WING, MULTIROTOR
from rssiloc.services.runtime.geo.fence import parse_fence
from rssiloc.services.runtime.information import expected_information
from tests.support.planner_state import FRAME, box_fence, estimate, ll, local, position, state

pytestmark = pytest.mark.timeout(60)














def test_the_plan_buys_information_about_each_region_place_by_its_probability() -> None:
    """An estimate whose region is two places (0.6 about the estimate, 0.35 far east): the linearisation holds
    both, weighted by their probability; a pass across the far place scores more than one about as far from the
    estimate and far from both; the rings are placed about each place at its own scale."""
    est = estimate(0.0, 0.0, (150.0**2, 0.0, 60.0**2), 330.0)
    places = tuple(RegionPlace(lat=la, lon=lo, mass=m, radius_m=r)
                   for (la, lo), m, r in ((ll(5.0, 0.0), 0.6, 70.0), (ll(300.0, 0.0), 0.35, 50.0)))
    est = msgspec.structs.replace(est, region_pieces=2, region_top_mass=0.6, region_places=places)
    lin = strategy.linearisation(ChannelView(0, est, None, SampleTrack.empty()), FRAME, 20.0)
    assert len(lin.hypotheses) == 2 and lin.scales == (70.0, 50.0)
    assert lin.hypotheses[0] == pytest.approx((0.0, 0.0), abs=1e-6)  # the place holding the estimate: at it
    assert lin.hypotheses[1] == pytest.approx((300.0, 0.0), abs=1e-6)
    assert sum(lin.weights) == pytest.approx(1.0)
    far = [w for sol, w in zip(lin.sols, lin.weights, strict=True) if sol.x_m > 150.0]
    assert sum(far) == pytest.approx(0.35 / 0.95)
    s = np.linspace(-60.0, 60.0, 13)
    across_far = np.stack((np.full_like(s, 330.0), s), axis=-1)
    elsewhere = np.stack((np.full_like(s, 150.0), s - 330.0), axis=-1)  # about as far from the estimate, far from both
    total, _per = strategy.score_paths(np.stack((across_far, elsewhere)), 38.5, {0: lin})
    assert total[0] > total[1]


@pytest.mark.parametrize("places", [
    ((5.0, 0.6, 1e300), (300.0, 0.3, 50.0)),  # a place as wide as the numbers go
    ((5.0, 0.0, 0.0), (300.0, 0.0, 0.0)),  # no probability and no width anywhere
    ((5.0, 1.0, 1e-300),),
])
def test_odd_region_places_still_give_a_finite_decision(places: tuple[tuple[float, float, float], ...]) -> None:
    """Whatever valid places an Estimate carries (any mass 0-1, any radius >= 0), choose decides, finitely."""
    pl = tuple(RegionPlace(lat=ll(x, 0.0)[0], lon=ll(x, 0.0)[1], mass=m, radius_m=r) for x, m, r in places)
    est = msgspec.structs.replace(estimate(0.0, 0.0, (150.0**2, 0.0, 60.0**2), 330.0), region_places=pl)
    d = strategy.choose(state({0: est}, position(0.0, -150.0)), 10**18)
    assert d.waypoints and d.information_gain is not None and math.isfinite(d.information_gain)


def test_crossing_the_long_axis_beats_crossing_the_short_one() -> None:
    """An ellipse long east-west (sd 80 m) and narrow north-south (sd 15 m). RSSI measures range, so a reading
    informs along its line of sight to the transmitter: a pass crossing the long axis (north-south, beyond its end)
    looks along the uncertain direction and beats the same pass crossing the short axis (east-west, off its side),
    at every distance; and the expected 95% radius after it is the smaller."""
    est = estimate(0.0, 0.0, (80.0**2, 0.0, 15.0**2), 200.0)
    lin = strategy.linearisation(ChannelView(0, est, None, SampleTrack.empty()), FRAME, 20.0)
    s = np.linspace(-40.0, 40.0, 21)
    for dist in (60.0, 100.0, 150.0):
        long_axis = np.stack((np.full_like(s, dist), s), axis=-1)
        short_axis = np.stack((s, np.full_like(s, dist)), axis=-1)
        total, per = strategy.score_paths(np.stack((long_axis, short_axis)), 38.5, {0: lin})
        assert total[0] > 1.4 * total[1], dist
        assert per[0][1][0] < per[0][1][1]


def test_choose_looks_along_the_uncertain_axis() -> None:
    """From south of an east-west ellipse the chosen point lies toward one end of the long axis, not straight at
    the estimate or away from it."""
    est = estimate(0.0, 0.0, (120.0**2, 0.0, 12.0**2), 260.0)
    d = strategy.choose(state({0: est}, position(0.0, -150.0)), 10**18)
    assert d.channel == 0 and d.waypoints
    x, y = local(d.waypoints[0].lat, d.waypoints[0].lon)
    assert abs(x) > 40.0 and abs(x) > abs(y)
    assert d.predicted_radius95_m is not None and d.predicted_radius95_m < 260.0
    assert d.information_gain is not None and d.information_gain > 0


def test_revisits_count_nothing() -> None:
    """Readings where readings were already taken add (almost) nothing: the planner does not creep about one spot."""
    past = np.array([[60.0, 0.0], [60.0, 10.0]])
    paths = np.stack((np.full((10, 2), [60.0, 5.0]), np.full((10, 2), [60.0, 200.0])))
    w = strategy.revisit_weights(paths, past)
    assert w[0].max() < 0.3 and w[1].min() > 0.99
    assert np.all(strategy.revisit_weights(paths, None) == 1.0)


def test_a_hover_adds_one_reading_only() -> None:
    """The hover trap: readings repeated at one place share one shadowing value; the AR(1) whitening the strategy
    assumes (CORR_M) counts them once."""
    est = estimate(0.0, 0.0, (50.0**2, 0.0, 50.0**2), 120.0)
    lin = strategy.linearisation(ChannelView(0, est, None, SampleTrack.empty()), FRAME, 20.0)
    one = np.full((1, 1, 3), [60.0, 0.0, 38.5])
    many = np.full((1, 30, 3), [60.0, 0.0, 38.5])
    a = expected_information(one, lin.sols[0], lin.prior, COVERAGE_INFLATION).logdet_gain[0]
    b = expected_information(many, lin.sols[0], lin.prior, COVERAGE_INFLATION).logdet_gain[0]
    assert b == pytest.approx(a, rel=1e-9)
    # and a multirotor candidate that reaches its target early scores its hover at nothing
    paths, fly_s = cand.multirotor_paths((0.0, 0.0), np.array([[30.0, 0.0]]), 10.0, 30)
    assert fly_s[0] == pytest.approx(3.0)
    assert np.all(paths[0, 3:] == paths[0, 3])


def test_waypoints_respect_the_fence_and_a_no_go_zone() -> None:
    """The estimate sits in a no-go zone near the fence's edge: every decision passes the planner's safety gate."""
    fence = box_fence(300.0, 250.0, hole=(150.0, 100.0, 60.0))
    for af in (MULTIROTOR, FIXED_WING):
        for px, py in ((-200.0, -150.0), (0.0, 0.0), (250.0, -200.0)):
            est = estimate(150.0, 100.0, (90.0**2, 20.0, 60.0**2), 200.0)
            # a fixed-wing flies inward (one flying at the fence within its turn radius cannot stay inside)
            r = math.hypot(px, py) or 1.0
            inward = (-15.0 * px / r, -15.0 * py / r) if px or py else (0.0, 15.0)
            v = inward if af is FIXED_WING else (0.0, 0.0)
            pos = position(px, py, ve=v[0], vn=v[1])
            st = state({0: est}, pos, fence, af)
            d = strategy.choose(st, 10**18)
            assert d.waypoints, d.reason
            assert safety.path_reason(pos, d.waypoints, fence, 20.0, 100.0, af) is None, (af.name, px, py)


def test_airframe_limits() -> None:
    """Fixed-wing: the predicted tracks turn no tighter than the minimum radius, the waypoint carries the loiter
    radius; multirotor: speed within its limits, hover (radius 0)."""
    v, r_min = 20.0, 60.0
    paths = cand.fixed_wing_paths((0.0, 0.0), 0.0, np.array([[300.0, -300.0], [-200.0, 0.0], [0.0, 50.0]]),
                                  cand.FixedWing(v, r_min, 80.0), 40)
    step = np.diff(np.concatenate((np.zeros((3, 1, 2)), paths), axis=1), axis=1)
    assert np.allclose(np.hypot(step[..., 0], step[..., 1])[:, 1:], v, rtol=0.05)
    heading = np.unwrap(np.arctan2(step[..., 0], step[..., 1]), axis=1)
    assert np.abs(np.diff(heading, axis=1)).max() <= v / r_min * 1.0 + 1e-9  # rad per 1 s reading
    est = estimate(0.0, 0.0, (60.0**2, 0.0, 60.0**2), 150.0)
    d = strategy.choose(state({0: est}, position(-300.0, -300.0, ve=20.0), box_fence(800.0, 800.0), FIXED_WING),
                        10**18)
    assert d.waypoints[0].loiter_radius_m == FIXED_WING.loiter_radius_m
    assert d.speed_mps == FIXED_WING.cruise_mps
    d = strategy.choose(state({0: est}, position(-200.0, -200.0)), 10**18)
    assert d.waypoints[0].loiter_radius_m == 0.0
    assert d.speed_mps is not None and MULTIROTOR.min_speed_mps <= d.speed_mps <= MULTIROTOR.max_speed_mps
    assert MULTIROTOR.guided_max_mps is not None and d.speed_mps <= MULTIROTOR.guided_max_mps  # what ArduCopter flies
    assert d.waypoints[0].rel_alt_m == 40.0


def test_a_target_behind_may_be_turned_to_either_way() -> None:
    """Heading north: a point ahead or beside is not ambiguous, and forcing a turn direction changes nothing there; a
    point more than 120 deg off the course is, and its forced right and left turns go east and west first, each at no
    more than the turn rate, both ending on the same loiter circle."""
    wing = cand.FixedWing(20.0, 58.0, 60.0)
    targets = np.array([[100.0, 300.0], [400.0, 0.0], [-100.0, -300.0], [100.0, -300.0]])
    assert cand.ambiguous_turns((0.0, 0.0), 0.0, targets, wing).tolist() == [False, False, True, True]
    short, right, left = (cand.fixed_wing_paths((0.0, 0.0), 0.0, targets, wing, 60, 1.0, turn)
                          for turn in (0.0, 1.0, -1.0))
    assert np.array_equal(short[:2], right[:2]) and np.array_equal(short[:2], left[:2])
    assert (right[2:, :5, 0] > 0.0).all() and (left[2:, :5, 0] < 0.0).all()
    assert np.array_equal(short[2], left[2]) and np.array_equal(short[3], right[3])  # the short way is one of them
    for p in (right, left):
        step = np.diff(np.concatenate((np.zeros((4, 1, 2)), p), axis=1), axis=1)
        heading = np.unwrap(np.arctan2(step[..., 0], step[..., 1]), axis=1)
        assert np.abs(np.diff(heading, axis=1)).max() <= 20.0 / 58.0 + 1e-9
        assert np.hypot(*(p[2:, -1] - targets[2:]).T) == pytest.approx([60.0, 60.0], abs=15.0)


def test_found_channels_are_left_and_all_found_is_no_waypoint() -> None:
    small = estimate(-100.0, 0.0, (36.0, 0.0, 36.0), 15.0, channel=0)
    big = estimate(200.0, 100.0, (90.0**2, 0.0, 90.0**2), 220.0, channel=1)
    assert strategy.is_found(small, 20.0) and not strategy.is_found(big, 20.0)
    assert not strategy.is_found(estimate(0.0, 0.0, (36.0, 0.0, 36.0), 15.0, ambiguous=True), 20.0)
    d = strategy.choose(state({0: small, 1: big}, position(0.0, 0.0)), 10**18)
    assert d.channel == 1
    d = strategy.choose(state({0: small, 1: big}, position(0.0, 0.0), found=frozenset({0, 1})), 10**18)
    assert d.waypoints == [] and "found" in d.reason
    # qualifying but not yet confirmed by the planner (not in state.found): still flown about, no hover meanwhile
    d = strategy.choose(state({0: small, 1: big}, position(0.0, 0.0), found=frozenset({1})), 10**18)
    assert d.waypoints and d.channel == 0
    d = strategy.choose(state({0: big}, position(0.0, 0.0), time_left_s=0.0), 10**18)
    assert d.waypoints == [] and "budget" in d.reason


def test_no_estimate_yet_flies_the_exploration_loop() -> None:
    fence = box_fence(150.0, 135.0)
    pos = (0.0, -120.0)
    seen = []
    for _ in range(40):  # follow the carrot: the aircraft goes round the loop counter-clockwise, inside the fence
        st = state({0: None}, position(*pos), fence)
        d = strategy.choose(st, 10**18)
        assert d.channel is None and d.waypoints and d.extra.get("explore") == 1.0
        assert safety.path_reason(st.position, d.waypoints, fence, 20.0, 100.0, MULTIROTOR) is None
        tx, ty = local(d.waypoints[0].lat, d.waypoints[0].lon)
        dx, dy = tx - pos[0], ty - pos[1]
        pos = (pos[0] + 20.0 * dx / math.hypot(dx, dy), pos[1] + 20.0 * dy / math.hypot(dx, dy))
        seen.append(math.atan2(pos[1], pos[0]))
    turned = np.sum(np.diff(np.unwrap(seen)))
    assert turned > 1.5 * math.pi  # most of a lap, counter-clockwise


def test_deterministic() -> None:
    ests = {0: estimate(50.0, 80.0, (70.0**2, 300.0, 40.0**2), 150.0, 0),
            2: estimate(-150.0, 10.0, (50.0**2, -100.0, 90.0**2), 180.0, 2, ambiguous=True)}
    a = strategy.choose(state(ests, position(10.0, -100.0, ve=5.0)), 10**18)
    b = strategy.choose(state(ests, position(10.0, -100.0, ve=5.0)), 10**18)
    assert a == b and a.waypoints


def test_hill_climb_turns_right_when_the_power_drops() -> None:
    fence = box_fence(400.0, 400.0)
    hc = HillClimb(channel=0, heading_rad=0.0)
    t = 10**18

    def st_at(x: float, y: float, rssi: list[tuple[int, float]]) -> SearchState:
        tr = SampleTrack(np.array([r[0] for r in rssi], dtype=np.int64), np.zeros(len(rssi)), np.zeros(len(rssi)),
                         np.zeros(len(rssi)), np.zeros(len(rssi)), np.array([r[1] for r in rssi]))
        return SearchState("v1", position(x, y), {0: ChannelView(0, None, None, tr)}, frozenset(), MULTIROTOR, fence,
                           40.0, 20.0, 100.0, 500.0, 20.0)

    d = hc.choose(st_at(0.0, 0.0, []), t)
    assert local(d.waypoints[0].lat, d.waypoints[0].lon) == pytest.approx((0.0, STEP_M), abs=0.01)  # north
    d = hc.choose(st_at(0.0, STEP_M, [(t + 1, -60.0)]), t + 5 * 10**9)  # step 1 flown: power -60
    assert local(d.waypoints[0].lat, d.waypoints[0].lon) == pytest.approx((0.0, 2 * STEP_M), abs=0.01)
    d = hc.choose(st_at(0.0, 2 * STEP_M, [(t + 1, -60.0), (t + 6 * 10**9, -70.0)]), t + 10 * 10**9)  # dropped
    assert local(d.waypoints[0].lat, d.waypoints[0].lon) == pytest.approx((STEP_M, 2 * STEP_M), abs=0.01)  # east


def _survey(tx: tuple[float, float], seed: int = 0, noise_db: float = 1.0) -> tuple[np.ndarray, ...]:
    """Readings of a transmitter at tx (m) from a 40 m lawnmower over a 300 m square, ml's model (P0 -45 dBm at
    100 m, n 2.5), Gaussian noise."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for i, x in enumerate(np.arange(-140.0, 141.0, 40.0)):
        y = np.arange(-140.0, 141.0, 10.0)
        xs.append(np.full_like(y, x))
        ys.append(y if i % 2 == 0 else y[::-1])
    x, y = np.concatenate(xs), np.concatenate(ys)
    d = np.sqrt((x - tx[0]) ** 2 + (y - tx[1]) ** 2 + 38.5**2)
    rssi = -45.0 - 25.0 * np.log10(d / 100.0) + rng.normal(0.0, noise_db, x.size)
    return x, y, np.full_like(x, 38.5), rssi


def test_grid_posterior_peaks_at_the_transmitter() -> None:
    x, y, dz, rssi = _survey((60.0, -30.0))
    pts, mass = posterior.grid_posterior(x, y, dz, rssi, np.array([-150.0, -150.0, 150.0, 150.0]), 30.0)
    assert mass.sum() == pytest.approx(1.0)
    top = posterior.modes(pts, mass)
    assert top and math.dist(top[0][:2], (60.0, -30.0)) < 25.0
    assert all(m >= posterior.MIN_MASS for _x, _y, m in top)


def test_the_samples_second_opinion_gets_its_share() -> None:
    """ml says (-100, 100) with a small radius; the samples say (60, -30): the linearisation also buys information
    about the samples' place, OTHERS_WEIGHT of it, and the weights sum to 1."""
    x, y, dz, rssi = _survey((60.0, -30.0))
    lat, lon = FRAME.to_geodetic(x, y)
    tr = SampleTrack(np.arange(x.size, dtype=np.int64), lat, lon, dz + 140.0, dz + 1.5, rssi)
    est = estimate(-100.0, 100.0, (15.0**2, 0.0, 15.0**2), 40.0)
    lin = strategy.linearisation(ChannelView(0, est, None, tr), FRAME, 20.0, np.array([-150.0, -150.0, 150.0, 150.0]),
                                 38.5)
    assert sum(lin.weights) == pytest.approx(1.0)
    far = [w for s, w in zip(lin.sols, lin.weights, strict=True) if math.dist((s.x_m, s.y_m), (-100.0, 100.0)) > 40]
    assert sum(far) == pytest.approx(strategy.OTHERS_WEIGHT)
    assert any(math.dist(h, (60.0, -30.0)) < 40.0 for h in lin.hypotheses)


def test_explores_until_the_estimate_has_enough_samples() -> None:
    young = msgspec.structs.replace(estimate(0.0, 0.0, (50.0**2, 0.0, 50.0**2), 120.0),
                                    n_samples=strategy.MIN_SEARCH_SAMPLES - 1)
    d = strategy.choose(state({0: young}, position(0.0, -100.0)), 10**18)
    assert d.extra.get("explore") == 1.0 and d.channel is None and d.waypoints
    grown = msgspec.structs.replace(young, n_samples=strategy.MIN_SEARCH_SAMPLES)
    d = strategy.choose(state({0: grown}, position(0.0, -100.0)), 10**18)
    assert d.channel == 0 and "explore" not in d.extra


def test_refine_flies_on_about_the_found_channels() -> None:
    """--after-found refine: with every channel found the strategy still plans, about the found estimates, and its
    waypoint stays near them (the region is shrunk on toward REFINE_FRACTION x the found radius)."""
    small = estimate(-100.0, 0.0, (36.0, 0.0, 36.0), 15.0, channel=0)
    found = dataclasses.replace(state({0: small}, position(0.0, 0.0), found=frozenset({0})), refine=True)
    d = strategy.choose(found, 10**18)
    assert d.waypoints and d.channel == 0 and d.reason.startswith("refining the found")
    x, y = local(d.waypoints[0].lat, d.waypoints[0].lon)
    assert math.hypot(x + 100.0, y) < 150.0  # about the found estimate, not across the box
    assert d.information_gain is not None and d.information_gain > 0.0  # a 15 m region still has something to buy
    # refine asks nothing of a channel without a usable estimate: then it is the exploration as before
    assert strategy.choose(dataclasses.replace(found, channels={}), 10**18).channel is None


def test_fixed_wing_track_check_equals_the_segment_test() -> None:
    """safety.tracks_inside tests most track points by a half-step margin (plus the track margin) instead of every
    segment: on 100 seeded random fences and 50 random tracks each it agrees with the exact segment-by-segment test
    at the track margin."""
    rng = np.random.default_rng(1)
    tested = 0
    for _ in range(100):
        ang = np.linspace(0.0, 2.0 * np.pi, 8)[:-1] + rng.uniform(0.0, 0.5, 7)
        rad = rng.uniform(500.0, 900.0, 7)
        ring = [ll(float(r * np.cos(a)), float(r * np.sin(a))) for a, r in zip(ang, rad, strict=True)]
        fence = parse_fence({"type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in [*ring, ring[0]]]]})
        here = rng.uniform(-300.0, 300.0, 2)
        paths = here + np.cumsum(rng.normal(0.0, 20.0, (50, 60, 2)), axis=1)
        got = safety.tracks_inside(fence, here, paths, safety.track_margin_m(FIXED_WING))
        pts = np.concatenate((np.broadcast_to(here, (50, 1, 2)), paths), axis=1)
        margin = safety.track_margin_m(FIXED_WING)
        assert fence.edge_distance_xy(here[None])[0] > margin + safety.ALONG_EDGE_SLACK_M  # the full margin applies
        seg = fence.segments_inside_xy(pts[:, :-1].reshape(-1, 2), pts[:, 1:].reshape(-1, 2), margin).reshape(50, 60)
        want = seg.all(axis=1)
        assert np.array_equal(got, want)
        tested += int(want.sum())
    assert tested > 100  # both outcomes occur


def _commanded(st: SearchState, x: float, y: float) -> SearchState:
    lat, lon = ll(x, y)
    return dataclasses.replace(st, commanded=Waypoint(lat, lon, st.alt_m, FIXED_WING.loiter_radius_m))


def test_a_fixed_wing_keeps_its_commanded_point_unless_another_is_clearly_better() -> None:
    """strategy.COMMIT_MARGIN: the commanded point is scored as any candidate and kept unless one scores more than
    the margin better; a point that no longer passes the fence check, or scores far worse, is left."""
    est = estimate(150.0, 100.0, (80.0**2, 0.0, 80.0**2), 200.0)
    st = state({0: est}, position(-300.0, -300.0, ve=20.0), box_fence(800.0, 800.0), FIXED_WING)
    free = strategy.choose(st, 0)
    assert free.extra["kept"] == 0.0
    best = local(free.waypoints[0].lat, free.waypoints[0].lon)
    near = (best[0] + 30.0, best[1])  # as good as the best, to within the margin: kept, not re-commanded
    d = strategy.choose(_commanded(st, *near), 0)
    assert d.extra["kept"] == 1.0 and math.dist(local(d.waypoints[0].lat, d.waypoints[0].lon), near) < 1.0
    far = (-700.0, 700.0)  # a corner far from the estimate and behind the aircraft: clearly worse
    d = strategy.choose(_commanded(st, *far), 0)
    assert d.extra["kept"] == 0.0 and math.dist(local(d.waypoints[0].lat, d.waypoints[0].lon), best) < 1.0
    outside = (900.0, 0.0)  # outside the fence: never kept
    d = strategy.choose(_commanded(st, *outside), 0)
    assert d.extra["kept"] == 0.0 and math.dist(local(d.waypoints[0].lat, d.waypoints[0].lon), best) < 1.0
    rotor = strategy.choose(dataclasses.replace(_commanded(st, *near), airframe=MULTIROTOR,
                                                position=position(-300.0, -300.0)), 0)
    assert rotor.extra.get("kept", 0.0) == 0.0  # a multirotor re-plans freely (its legs are straight and short)
