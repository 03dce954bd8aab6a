"""People tracker: velocity, continuity, time order, coasting, clutter, occupancy rule.

Detections are synthesised from scripted ground truth with noise from seeded generators;
no rendering. The safety loop is modelled at 50 Hz; sensors run at their own rates.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safety.tracking import (
    NOISE_BY_KIND,
    PeopleTracker,
    SensorNoise,
    TrackerParams,
    TrackState,
    sensor_noise_for,
)
from safety.types import Category, Detection, Person

NS = 1_000_000_000
LOOP_HZ = 50.0

Truth = Callable[[float], Sequence[np.ndarray | None]]  # t_s -> floor positions (None: absent)


@dataclass(frozen=True)
class SimSensor:
    name: str
    rate_hz: float
    sigma_m: float
    phase_s: float = 0.0
    velocity_sigma_m_s: float | None = None  # measures velocity with this noise
    category: Category = Category.UNKNOWN


DEPTH = SimSensor("depth0", 30.0, 0.05, 0.004)
RADAR = SimSensor("radar0", 20.0, 0.15, 0.011, velocity_sigma_m_s=0.1)
ALL = frozenset({"depth0", "radar0", "thermal0", "rgb0"})


def _velocity(truth: Truth, t: float, i: int) -> np.ndarray:
    a, b = truth(t - 1e-3)[i], truth(t + 1e-3)[i]
    if a is None or b is None:
        return np.zeros(2)
    return (b - a) / 2e-3


def simulate(
    truth: Truth,
    sensors: Sequence[SimSensor],
    duration_s: float,
    seed: int,
    *,
    drop: Callable[[str, float, int], bool] = lambda s, t, i: False,
    clutter_per_frame: float = 0.0,
) -> list[tuple[int, list[Detection]]]:
    """Per 50 Hz cycle: (now_ns, detections of the sensor frames taken since the last one)."""
    rng = np.random.default_rng(seed)
    cycles: list[tuple[int, list[Detection]]] = []
    n = int(duration_s * LOOP_HZ)
    frame_idx = {s.name: 0 for s in sensors}
    for k in range(n):
        now = k / LOOP_HZ
        dets: list[Detection] = []
        for s in sensors:
            while s.phase_s + frame_idx[s.name] / s.rate_hz <= now:
                tf = s.phase_s + frame_idx[s.name] / s.rate_hz
                frame_idx[s.name] += 1
                t_ns = round(tf * NS)
                for i, p in enumerate(truth(tf)):
                    if p is None or drop(s.name, tf, i):
                        continue
                    xy = p + rng.normal(0.0, s.sigma_m, 2)
                    vel = None
                    if s.velocity_sigma_m_s is not None:
                        v = _velocity(truth, tf, i) + rng.normal(0.0, s.velocity_sigma_m_s, 2)
                        vel = (float(v[0]), float(v[1]), 0.0)
                    dets.append(Detection(s.name, t_ns, (float(xy[0]), float(xy[1]), 0.9),
                                          sigma_m=s.sigma_m, velocity_m_s=vel,
                                          category=s.category))
                for _ in range(rng.poisson(clutter_per_frame)):
                    xy = rng.uniform(-3.0, 3.0, 2)
                    dets.append(Detection(s.name, t_ns, (float(xy[0]), float(xy[1]), 0.9),
                                          sigma_m=s.sigma_m))
        cycles.append((round(now * NS), dets))
    return cycles


def run(tracker: PeopleTracker, cycles: list[tuple[int, list[Detection]]],
        healthy: frozenset[str] = ALL, robot: np.ndarray | None = None
        ) -> list[tuple[int, tuple[Person, ...]]]:
    return [(now, tracker.update(d, now, healthy, robot)) for now, d in cycles]


def walker(start: tuple[float, float], vel: tuple[float, float]) -> Callable[[float], np.ndarray]:
    s, v = np.array(start), np.array(vel)
    return lambda t: s + v * t


def id_switches(truth: Truth, outputs: list[tuple[int, tuple[Person, ...]]],
                gate_m: float = 0.6, after_s: float = 0.5) -> tuple[int, int]:
    """(ID switches, cycles where a present person had no confirmed track within gate)."""
    switches = misses = 0
    last: dict[int, int] = {}
    for now, people in outputs:
        t = now / NS
        if t < after_s:
            continue
        tracks = [p for p in people if p.confirmed]
        for i, p in enumerate(truth(t)):
            if p is None:
                continue
            if not tracks:
                misses += 1
                continue
            d = [math.hypot(q.position_m[0] - p[0], q.position_m[1] - p[1]) for q in tracks]
            j = int(np.argmin(d))
            if d[j] > gate_m:
                misses += 1
                continue
            tid = tracks[j].track_id
            if i in last and last[i] != tid:
                switches += 1
            last[i] = tid
    return switches, misses


def velocity_rms(truth: Truth, outputs: list[tuple[int, tuple[Person, ...]]],
                 after_s: float = 1.0) -> float:
    errs = []
    for now, people in outputs:
        t = now / NS
        if t < after_s:
            continue
        p = truth(t)[0]
        assert p is not None
        q = min(people, key=lambda q: math.hypot(q.position_m[0] - p[0], q.position_m[1] - p[1]))
        v = _velocity(truth, t, 0)
        errs.append(math.hypot(q.velocity_m_s[0] - v[0], q.velocity_m_s[1] - v[1]))
    return float(np.sqrt(np.mean(np.square(errs))))


# ---------------------------------------------------------------------- velocity

@pytest.mark.parametrize("speed", [1.0, 1.3, 1.6])
def test_velocity_error_of_a_walking_person_depth_and_radar(speed: float) -> None:
    w = walker((-3.0, 0.4), (speed * 0.8, speed * 0.6))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH, RADAR], 4.0, seed=int(speed * 10)))
    assert velocity_rms(truth, out) < 0.15
    assert all(p.velocity_measured for _, ps in out[60:] for p in ps if p.confirmed)
    assert id_switches(truth, out) == (0, 0)


@pytest.mark.parametrize("speed", [1.0, 1.6])
def test_velocity_error_depth_only(speed: float) -> None:
    w = walker((-3.0, 0.4), (speed, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH], 4.0, seed=3))
    assert velocity_rms(truth, out) < 0.25


def test_velocity_sigma_is_exported_and_bounds_the_error_of_a_steady_walker() -> None:
    w = walker((-3.0, 0.4), (1.3, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH], 4.0, seed=5))
    steady = [p for _, ps in out[60:] for p in ps if p.confirmed]
    assert steady and all(p.velocity_measured for p in steady)
    sig = np.array([p.velocity_sigma_m_s for p in steady])
    assert np.all(np.isfinite(sig)) and np.all(sig <= 0.5)
    # the 2-sigma bound holds the per-axis error of the steady walker
    err = np.array([abs(p.velocity_m_s[0] - 1.3) for p in steady])
    assert np.mean(err <= 2 * sig) > 0.95
    # a brand-new track's velocity is not known well enough to count as measured
    first = [p for _, ps in out[:3] for p in ps]
    assert all(p.velocity_sigma_m_s > 0.5 and not p.velocity_measured for p in first)


def test_velocity_not_measured_before_the_filter_converged() -> None:
    w = walker((0.0, 0.0), (1.3, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH], 0.2, seed=1))
    assert not any(p.velocity_measured for _, ps in out[:3] for p in ps)


# ---------------------------------------------------------------------- continuity

def test_two_people_crossing_keep_their_ids() -> None:
    # paths cross at 65 degrees; b passes the crossing 0.35 s after a (0.46 m apart then)
    a = walker((-2.5, -1.5), (1.3, 0.75))
    b = walker((-2.5 - 1.3 * 0.35, 1.9 + 0.95 * 0.35), (1.3, -0.95))
    truth: Truth = lambda t: [a(t), b(t)]  # noqa: E731
    for seed in range(3):
        out = run(PeopleTracker(), simulate(truth, [DEPTH, RADAR], 4.0, seed=seed))
        assert id_switches(truth, out) == (0, 0), seed


def test_head_on_pass_at_half_a_metre_keeps_ids() -> None:
    a = walker((-3.0, 0.25), (1.4, 0.0))
    b = walker((3.0, -0.25), (-1.4, 0.0))
    truth: Truth = lambda t: [a(t), b(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH, RADAR], 4.0, seed=5))
    assert id_switches(truth, out) == (0, 0)


def test_occlusion_keeps_the_track_and_its_id() -> None:
    w = walker((-3.0, 0.0), (1.2, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    hidden = lambda s, t, i: 1.5 <= t < 2.1  # noqa: E731  every sensor blind for 0.6 s
    tr = PeopleTracker()
    out = run(tr, simulate(truth, [DEPTH, RADAR], 4.0, seed=2, drop=hidden))
    assert id_switches(truth, out) == (0, 0)
    during = [ps for now, ps in out if 1.8 <= now / NS < 2.1]
    assert all(len(ps) == 1 and ps[0].confirmed for ps in during)  # coasting, still a person
    assert all(not ps[0].velocity_measured for ps in during)
    assert tr.counters["tracks_created"] == 1


def test_two_people_close_together_stay_two_tracks() -> None:
    a = walker((-3.0, 0.0), (1.2, 0.0))
    b = walker((-3.0, 0.5), (1.2, 0.0))  # side by side, 0.5 m apart
    truth: Truth = lambda t: [a(t), b(t)]  # noqa: E731
    out = run(PeopleTracker(), simulate(truth, [DEPTH, RADAR], 4.0, seed=8))
    assert id_switches(truth, out) == (0, 0)
    for _, ps in out[30:]:
        assert len({p.track_id for p in ps if p.confirmed}) == 2


# ---------------------------------------------------------------------- time order

def _final(tr: PeopleTracker, cycles: list[tuple[int, list[Detection]]]) -> Person:
    out = run(tr, cycles)
    (p,) = [p for p in out[-1][1] if p.confirmed]
    return p


def test_out_of_order_within_a_cycle_gives_the_same_estimate() -> None:
    w = walker((-2.0, 0.0), (1.3, 0.2))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    cycles = simulate(truth, [DEPTH, RADAR], 2.0, seed=4)
    ref = _final(PeopleTracker(), cycles)
    shuffled = [(now, list(reversed(d))) for now, d in cycles]
    got = _final(PeopleTracker(), shuffled)
    assert got.position_m == pytest.approx(ref.position_m, abs=1e-9)
    assert got.velocity_m_s == pytest.approx(ref.velocity_m_s, abs=1e-9)


def test_late_radar_frames_are_refiltered_to_the_in_order_estimate() -> None:
    w = walker((-2.0, 0.0), (1.3, 0.2))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    cycles = simulate(truth, [DEPTH, RADAR], 2.0, seed=4)
    ref = _final(PeopleTracker(), cycles)
    # every radar frame arrives 3 cycles (60 ms) late, after newer depth frames
    delayed: list[tuple[int, list[Detection]]] = [(now, []) for now, _ in cycles]
    for k, (_, dets) in enumerate(cycles):
        for d in dets:
            delayed[min(k + 3 if d.sensor == "radar0" else k, len(cycles) - 1)][1].append(d)
    tr = PeopleTracker()
    got = _final(tr, delayed)
    assert tr.counters["late_refiltered"] > 20
    assert tr.counters["late_beyond_history"] == 0
    assert got.position_m == pytest.approx(ref.position_m, abs=1e-9)
    assert got.velocity_m_s == pytest.approx(ref.velocity_m_s, abs=1e-9)


def test_detection_older_than_the_history_is_counted_and_still_occupies() -> None:
    tr = PeopleTracker(TrackerParams(history_s=0.2))
    w = walker((0.0, 0.0), (1.0, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    cycles = simulate(truth, [DEPTH], 1.0, seed=1)
    run(tr, cycles)
    now = cycles[-1][0] + NS // 50
    old = Detection("radar0", now - NS // 2, (2.0, 2.0, 0.9), sigma_m=0.1)  # 0.5 s old
    tracked = Detection("radar0", now - NS // 2 + 1, (0.5, 0.0, 0.9), sigma_m=0.1)
    people = tr.update([old, tracked], now, ALL)
    assert tr.counters["late_beyond_history"] == 1
    for d in (old,):
        assert any(math.hypot(p.position_m[0] - d.position_m[0],
                              p.position_m[1] - d.position_m[1]) <= d.radius_m for p in people)


def test_repeated_frames_are_not_filtered_twice() -> None:
    w = walker((0.0, 0.0), (1.0, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    cycles = simulate(truth, [DEPTH], 1.0, seed=1)
    ref = _final(PeopleTracker(), cycles)
    # the loop hands over the newest frame every cycle, new or not
    latest: list[Detection] = []
    repeated = []
    for now, dets in cycles:
        latest = dets or latest
        repeated.append((now, list(latest)))
    tr = PeopleTracker()
    got = _final(tr, repeated)
    assert tr.counters["repeated_frame"] > 0
    assert got.position_m == pytest.approx(ref.position_m, abs=1e-9)


def test_future_and_too_old_detections_are_counted_not_filtered() -> None:
    tr = PeopleTracker()
    now = 10 * NS
    future = Detection("depth0", now + NS, (1.0, 1.0, 0.9))
    old = Detection("depth0", now - 5 * NS, (-1.0, 1.0, 0.9))
    people = tr.update([future, old], now, ALL)
    assert tr.counters["future"] == 1 and tr.counters["too_old"] == 1
    assert tr.counters["tracks_created"] == 0
    assert len(people) == 2  # both still occupy (satellites)


def test_a_sensors_word_stands_until_its_next_frame() -> None:
    tr = PeopleTracker()
    # depth tracks a person at x=0; thermal (9 Hz, coarse) puts it 0.45 m away: the thermal
    # detection joins the track but is not covered by it, so a satellite represents it
    frame0 = [Detection("depth0", 0, (0.0, 0.0, 0.9), sigma_m=0.05),
              Detection("thermal0", 0, (0.45, 0.0, 0.9), sigma_m=0.25)]
    people = tr.update(frame0, 0, ALL)
    assert tr.counters["tracks_created"] == 1 and len(people) == 2
    for k in range(1, 5):  # depth frames only, every 20 ms: thermal's word stands
        t = k * NS // 50
        people = tr.update([Detection("depth0", t, (0.0, 0.0, 0.9))], t, ALL)
        assert any(abs(p.position_m[0] - 0.45) < 1e-9 for p in people), k
    t = 5 * NS // 50  # thermal's next frame agrees with depth
    people = tr.update([Detection("thermal0", t, (0.05, 0.0, 0.9), sigma_m=0.25),
                        Detection("depth0", t, (0.0, 0.0, 0.9))], t, ALL)
    assert len(people) == 1
    # from here on depth keeps seeing the person at x=0 every cycle
    def cycle(dt_ns: int, *extra: Detection, healthy: frozenset[str] = ALL,
              frames: dict[str, int] | None = None) -> int:
        now = t + dt_ns
        dets = [Detection("depth0", now, (0.0, 0.0, 0.9)), *extra]
        return len(tr.update(dets, now, healthy, sensor_frames_ns=frames))

    thermal_off = Detection("thermal0", t + 1, (0.45, 0.0, 0.9), sigma_m=0.25)
    assert cycle(1, thermal_off) == 2
    assert cycle(2) == 2
    # a frame without detections ends the hold when the loop says the sensor delivered one
    assert cycle(3, frames={"thermal0": t + 3}) == 1
    # a held frame of a sensor that turned unhealthy no longer counts
    assert cycle(4, Detection("thermal0", t + 4, (0.45, 0.0, 0.9), sigma_m=0.25)) == 2
    assert cycle(5, healthy=ALL - {"thermal0"}) == 1
    # without news, a held frame expires occupancy_hold_s after it was handed over
    assert cycle(6, Detection("thermal0", t + 6, (0.45, 0.0, 0.9), sigma_m=0.25)) == 2
    assert cycle(6 + NS // 10) == 2
    assert cycle(6 + NS // 5) == 1


def test_clock_jumps_keep_occupancy_and_do_not_crash() -> None:
    w = walker((0.0, 0.0), (1.0, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    tr = PeopleTracker()
    run(tr, simulate(truth, [DEPTH], 1.0, seed=1))
    for now in (NS // 2, 100 * NS, 100 * NS + NS // 50):  # back 0.5 s, then ahead 99 s
        d = Detection("depth0", now, (5.0, 5.0, 0.9))
        people = tr.update([d], now, ALL)
        assert any(math.hypot(p.position_m[0] - 5.0, p.position_m[1] - 5.0) <= 0.3
                   for p in people)
        assert all(math.isfinite(p.sigma_m) and math.isfinite(p.position_m[0]) for p in people)
    assert len(tr.update([], 100 * NS + NS // 25, ALL)) == 1  # the old track is gone


def test_malformed_detections_are_counted_and_do_not_poison_the_filter() -> None:
    tr = PeopleTracker()
    good = Detection("depth0", 0, (1.0, 1.0, 0.9))
    bad = [Detection("depth0", 0, (math.nan, 1.0, 0.9)),
           Detection("radar0", 0, (1.0, 1.0, 0.9), velocity_m_s=(math.inf, 0.0, 0.0)),
           Detection("rgb0", 0, (1.0, 1.0, 0.9), sigma_m=0.0),
           Detection("rgb0", 1, (1.0, 1.0, 0.9), radius_m=-0.1)]
    people = tr.update([good, *bad], 0, ALL)
    assert tr.counters["invalid"] == 4
    assert len(people) == 1 and all(math.isfinite(v) for v in people[0].position_m)


# ---------------------------------------------------------------------- coasting

def _stop_seen_at(t_stop: float) -> tuple[Truth, list[tuple[int, list[Detection]]]]:
    w = walker((-1.0, 0.0), (1.0, 0.0))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    cycles = simulate(truth, [DEPTH, RADAR], 6.0, seed=6, drop=lambda s, t, i: t >= t_stop)
    return truth, cycles


def test_track_lost_near_the_robot_coasts_with_growing_uncertainty() -> None:
    params = TrackerParams(max_coast_s=0.5, max_coast_near_robot_s=2.0, near_robot_m=2.0)
    tr = PeopleTracker(params)
    _, cycles = _stop_seen_at(1.0)
    robot = np.array([[0.5, 0.5, 0.0]])  # the robot is next to where the person vanished
    out = run(tr, cycles, robot=robot)
    present = [(now / NS, ps[0]) for now, ps in out if ps]
    t_last = present[-1][0]
    assert 2.9 <= t_last <= 3.05  # lost at 1.0 s, kept for 2.0 s
    coasting = [p for t, p in present if t > 1.25]
    sigmas = [p.sigma_m for p in coasting]
    assert all(b >= a for a, b in itertools.pairwise(sigmas))
    assert sigmas[-1] > 3 * sigmas[0]
    assert all(p.confirmed and not p.velocity_measured for p in coasting)
    # the velocity decays: the coasting person does not run away
    assert abs(coasting[-1].position_m[0] - 0.0) < 1.0


def test_seen_by_names_only_the_sensors_that_saw_the_person_lately() -> None:
    # depth and radar until 1.0 s, then depth alone until 2.0 s, then nobody (coasting):
    # the intrusion distance C follows the sensors that see the body now.
    def drop(sensor: str, t: float, i: int) -> bool:
        return t > 2.0 or (sensor == "radar0" and t > 1.0)

    params = TrackerParams(max_coast_near_robot_s=2.0, near_robot_m=2.0)
    cycles = simulate(lambda t: [np.array([1.0, 0.0])], [DEPTH, RADAR], 3.0, seed=5, drop=drop)
    out = {round(now / NS, 2): ps for now, ps in run(PeopleTracker(params), cycles,
                                                     robot=np.array([[1.5, 0.0, 0.0]]))}
    assert params.extent_window_s == 0.5
    assert out[0.9][0].seen_by == ("depth0", "radar0")
    assert out[1.4][0].seen_by == ("depth0", "radar0")  # the radar's last is 0.4 s old
    assert out[1.6][0].seen_by == ("depth0",)
    assert out[1.6][0].sources == ("depth0", "radar0")
    coasting = out[2.6][0]
    assert coasting.confirmed and coasting.seen_by == ()


def test_a_sensor_whose_newest_frame_misses_the_person_no_longer_sees_it() -> None:
    # the radar keeps delivering frames (sensor_frames_ns) but stops seeing the person at
    # 1.0 s: from its next frame on it is not in seen_by, without waiting for the window
    def drop(sensor: str, t: float, i: int) -> bool:
        return sensor == "radar0" and t > 1.0

    cycles = simulate(lambda t: [np.array([1.0, 0.0])], [DEPTH, RADAR], 1.5, seed=6, drop=drop)
    tr = PeopleTracker()
    seen = {}
    for now, dets in cycles:
        frames = {"radar0": now} if now > 1.0 * NS else None
        people = tr.update(dets, now, ALL, None, frames)
        seen[round(now / NS, 2)] = people[0].seen_by if people else None
    assert seen[0.98] == ("depth0", "radar0")
    assert seen[1.02] == ("depth0",) and seen[1.4] == ("depth0",)
    # a sensor that is not healthy sees nobody, from the cycle it is judged so
    people = tr.update([], cycles[-1][0] + NS // 50, frozenset({"radar0"}), None, None)
    assert people and people[0].seen_by == ()


def test_track_lost_far_from_the_robot_is_deleted_sooner() -> None:
    params = TrackerParams(max_coast_s=0.5, max_coast_near_robot_s=2.0, near_robot_m=2.0)
    tr = PeopleTracker(params)
    _, cycles = _stop_seen_at(1.0)
    out = run(tr, cycles, robot=np.array([[10.0, 10.0]]))
    t_last = max(now / NS for now, ps in out if ps)
    assert 1.45 <= t_last <= 1.55
    assert tr.counters["tracks_deleted"] == 1


def test_without_robot_points_every_track_counts_as_near() -> None:
    params = TrackerParams(max_coast_s=0.5, max_coast_near_robot_s=2.0)
    tr = PeopleTracker(params)
    _, cycles = _stop_seen_at(1.0)
    out = run(tr, cycles)
    assert max(now / NS for now, ps in out if ps) >= 2.9


# ---------------------------------------------------------------------- clutter, failures

def test_clutter_makes_tentative_tracks_only() -> None:
    w = walker((-3.0, -1.0), (1.3, 0.5))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    tr = PeopleTracker()
    # 15 clutter detections a second over 36 m², from both sensors
    cycles = simulate(truth, [DEPTH, RADAR], 4.0, seed=9, clutter_per_frame=0.3)
    out = run(tr, cycles)
    assert id_switches(truth, out) == (0, 0)
    false_confirmed = {p.track_id for now, ps in out for p in ps if p.confirmed
                       and math.hypot(p.position_m[0] - w(now / NS)[0],
                                      p.position_m[1] - w(now / NS)[1]) > 1.0}
    assert len(false_confirmed) <= 2
    # every clutter detection was still represented in its cycle (occupancy rule)
    assert tr.counters["tracks_created"] > 30


def test_failed_sensor_is_ignored_and_tracking_continues() -> None:
    w = walker((-3.0, 0.0), (1.2, 0.3))
    truth: Truth = lambda t: [w(t)]  # noqa: E731
    tr = PeopleTracker()
    cycles = simulate(truth, [DEPTH, RADAR], 4.0, seed=10)
    out = []
    for now, dets in cycles:
        healthy = ALL if now < 2 * NS else ALL - {"depth0"}
        out.append((now, tr.update(dets, now, healthy)))
    assert id_switches(truth, out) == (0, 0)
    assert tr.counters["ignored_unhealthy"] > 50
    assert all(ps[0].sources for _, ps in out[120:])


def test_per_sensor_noise_model_weights_the_precise_sensor() -> None:
    # radar claims 0.05 m but its noise model says it is 4x worse
    params = TrackerParams(sensor_noise={"radar0": SensorNoise(sigma_scale=4.0)})
    tr = PeopleTracker(params)
    tr.update([Detection("depth0", 0, (0.0, 0.0, 0.9), sigma_m=0.05),
               Detection("radar0", 0, (0.2, 0.0, 0.9), sigma_m=0.05)], 0, ALL)
    (p,) = [p for p in tr.update([], 0, ALL) if p.track_id == 1]
    assert 0.0 < p.position_m[0] < 0.02  # 1/(1+16) of the way to the radar


def test_sensor_noise_by_kind_with_overrides() -> None:
    custom = SensorNoise(min_sigma_m=0.5)
    noise = sensor_noise_for({"radar0": "radar", "cam": "rgb", "x": "lidar"}, {"cam": custom})
    assert noise["radar0"] == NOISE_BY_KIND["radar"]
    assert noise["cam"] is custom and noise["x"] == SensorNoise()
    assert TrackerParams(sensor_noise=noise).noise_for("radar0").velocity_sigma_m_s == 0.25
    assert TrackerParams(sensor_noise=noise).noise_for("other") == SensorNoise()


def test_states_and_counters_are_exposed() -> None:
    tr = PeopleTracker(TrackerParams(confirm_hits=2))
    tr.update([Detection("depth0", 0, (0.0, 0.0, 0.9))], 0, ALL)
    assert tr.track_states() == {1: TrackState.TENTATIVE}
    tr.update([Detection("depth0", NS // 30, (0.0, 0.0, 0.9))], NS // 30, ALL)
    assert tr.track_states() == {1: TrackState.CONFIRMED}
    tr.update([], NS // 2, ALL)
    assert tr.track_states() == {1: TrackState.COASTING}
    assert tr.counters["detections"] == 2


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(accel_sigma_m_s2=0.0), "accel_sigma_m_s2 must be > 0"),
    (dict(confirm_hits=0), "confirm_hits must be >= 1"),
    (dict(coverage_tol_m=-1.0), "coverage_tol_m must be >= 0"),
    (dict(max_coast_s=0.1, coast_after_s=0.2), "max_coast_s"),
    (dict(object_evidence_sensors=frozenset({"a"}), object_overridable_sensors=frozenset({"a"})),
     "both object evidence and overridable"),
])
def test_bad_params_name_the_field(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TrackerParams(**kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- occupancy property

SENSORS = ("depth0", "radar0", "thermal0", "rgb0")
_coord = st.floats(-4.0, 4.0, allow_nan=False)
_det = st.builds(
    lambda s, x, y, r, sig, cat, dt_ms: (s, x, y, r, sig, cat, dt_ms),
    st.sampled_from(SENSORS), _coord, _coord, st.floats(0.1, 0.5), st.floats(0.01, 0.5),
    st.sampled_from(list(Category)), st.integers(-200, 0))
_cycle = st.lists(_det, max_size=8)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cycles=st.lists(_cycle, min_size=1, max_size=4),
       healthy=st.sets(st.sampled_from(SENSORS), min_size=1))
def test_every_non_object_detection_of_a_healthy_sensor_is_represented(
        cycles: list[list[tuple[str, float, float, float, float, Category, int]]],
        healthy: set[str]) -> None:
    """...in its own cycle, and while it is its sensor's newest frame (up to the hold)."""
    tol = 0.05
    tr = PeopleTracker(TrackerParams(coverage_tol_m=tol))
    # sensor -> (newest frame t, handed over at, its detections)
    newest: dict[str, tuple[int, int, list[Detection]]] = {}
    for k, raw in enumerate(cycles):
        now = (k + 1) * NS // 10  # 100 ms apart: within the 150 ms hold
        dets = [Detection(s, now + dt * 1_000_000, (x, y, 0.9), radius_m=r, sigma_m=sig,
                          category=cat) for s, x, y, r, sig, cat, dt in raw]
        people = tr.update(dets, now, frozenset(healthy))
        must = list(dets)
        for sensor in {d.sensor for d in dets}:
            t_new = max(d.t_ns for d in dets if d.sensor == sensor)
            if sensor not in newest or t_new > newest[sensor][0]:
                newest[sensor] = (t_new, now, [d for d in dets if d.sensor == sensor
                                               and d.t_ns == t_new])
        for _, handed, held in newest.values():
            if now - handed <= 150_000_000:  # TrackerParams.occupancy_hold_s
                must.extend(held)
        for d in must:
            if d.sensor not in healthy or d.category is Category.OBJECT:
                continue
            gaps = [math.hypot(p.position_m[0] - d.position_m[0], p.position_m[1] - d.position_m[1])
                    for p in people if p.category is not Category.OBJECT]
            assert gaps and min(gaps) <= d.radius_m + tol + 1e-9
