"""ISO/TS 15066 separation, the speed root, ISO 13855 helpers, stopping models."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safety.ssm import (
    human_speed,
    intrusion_distance,
    iso13855_minimum_distance,
    max_robot_speed,
    protective_separation_distance,
)
from safety.stopping import ConstantDeceleration, StoppingModel, StoppingTable

# --- the test vectors (keep them) -------------------------------------------


def test_protective_separation_distance_vector() -> None:
    v_r, t_s = 0.4, 0.31
    s_p = protective_separation_distance(v_h=1.6, v_r=v_r, t_r=0.1, t_s=t_s, s_s=v_r * t_s,
                                         c=0.16, z_d=0.16, z_r=0.00004)
    assert float(s_p) == pytest.approx(1.14004, abs=1e-9)


def test_max_robot_speed_vector_no_human_speed() -> None:
    v = max_robot_speed(separation=1.0, v_h=0.0, t_r=0.15, a_stop=0.1, c=0.3)
    assert float(v) == pytest.approx(0.35947, abs=5e-6)


def test_max_robot_speed_vector_walking() -> None:
    v = max_robot_speed(separation=2.0, v_h=1.6, t_r=0.1, a_stop=1.0, c=0.3)
    assert float(v) == pytest.approx(0.74336, abs=5e-6)


# --- properties ---------------------------------------------------------------------


def test_keyword_only() -> None:
    with pytest.raises(TypeError):
        max_robot_speed(1.0, 0.0, 0.1, 1.0, 0.3)  # type: ignore[misc]
    with pytest.raises(TypeError):
        protective_separation_distance(1.6, 0.4, 0.1, 0.3, 0.1, 0.1, 0.1, 0.0)  # type: ignore[misc]


@settings(max_examples=60, deadline=None)
@given(sep=st.floats(0.0, 6.0), v_h=st.floats(0.0, 3.0), t_r=st.floats(0.01, 0.5),
       a=st.floats(0.1, 10.0), c=st.floats(0.0, 1.0), z_d=st.floats(0.0, 0.5))
def test_max_speed_puts_the_robot_exactly_on_the_protective_distance(
        sep: float, v_h: float, t_r: float, a: float, c: float, z_d: float) -> None:
    v = float(max_robot_speed(separation=sep, v_h=v_h, t_r=t_r, a_stop=a, c=c, z_d=z_d,
                              z_r=0.001))
    assert v >= 0.0
    s_p = float(protective_separation_distance(v_h=v_h, v_r=v, t_r=t_r, t_s=v / a,
                                               s_s=v * v / (2 * a), c=c, z_d=z_d, z_r=0.001))
    if v > 0.0:
        assert s_p == pytest.approx(sep, rel=1e-9, abs=1e-9)
    else:
        assert s_p >= sep - 1e-12  # even a stopped robot is too close


def test_max_speed_is_zero_at_and_inside_the_static_distance_dense() -> None:
    static = 1.6 * 0.1 + 0.3 + 0.1  # v_h t_r + c + z_d
    seps = static + np.array([-1e-3, -1e-9, 0.0, 1e-9, 1e-6, 1e-3])
    v = max_robot_speed(separation=seps, v_h=1.6, t_r=0.1, a_stop=2.0, c=0.3, z_d=0.1)
    assert np.all(v[:3] == 0.0)
    assert np.all(v[3:] > 0.0)
    assert np.all(np.diff(v) >= 0.0)


def test_max_speed_vectorised_matches_scalar() -> None:
    rng = np.random.default_rng(1)
    sep = rng.uniform(0, 5, 10_000)
    vh = rng.uniform(0, 2, 10_000)
    v = max_robot_speed(separation=sep, v_h=vh, t_r=0.12, a_stop=2.5, c=0.2, z_d=0.05)
    assert v.shape == (10_000,)
    for i in (0, 17, 9999):
        assert v[i] == pytest.approx(float(max_robot_speed(
            separation=sep[i], v_h=vh[i], t_r=0.12, a_stop=2.5, c=0.2, z_d=0.05)))


@pytest.mark.parametrize(("d_m", "c_m"), [
    (0.014, 0.0), (0.010, 0.0), (0.020, 0.048), (0.030, 0.128), (0.040, 0.208),
    (0.0401, 0.85), (0.070, 0.85), (0.2, 0.85),
])
def test_intrusion_distance_iso13855(d_m: float, c_m: float) -> None:
    assert intrusion_distance(detection_capability_m=d_m) == pytest.approx(c_m)


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan")])
def test_intrusion_distance_rejects_bad_capability(bad: float) -> None:
    with pytest.raises(ValueError, match="detection capability must be > 0 m"):
        intrusion_distance(detection_capability_m=bad)


def test_human_speed_rule_dense_around_half_a_metre() -> None:
    seps = np.array([0.0, 0.4999999, 0.5, 0.5000001, 1.0, 5.0])
    assert human_speed(separation=seps) == pytest.approx([2.0, 2.0, 2.0, 1.6, 1.6, 1.6])


def test_iso13855_minimum_distance() -> None:
    # 2000 mm/s first: 2.0 * 0.1 + 0.2 = 0.4 <= 0.5 -> kept.
    assert iso13855_minimum_distance(t_s=0.1, c=0.2) == pytest.approx(0.4)
    # 2.0 * 0.3 + 0.2 = 0.8 > 0.5 -> 1.6 * 0.3 + 0.2 = 0.68.
    assert iso13855_minimum_distance(t_s=0.3, c=0.2) == pytest.approx(0.68)
    # 2.0 * 0.16 + 0.2 = 0.52 > 0.5 -> 1.6 * 0.16 + 0.2 = 0.456 < 0.5 -> 0.5.
    assert iso13855_minimum_distance(t_s=0.16, c=0.2) == pytest.approx(0.5)


# --- stopping models ----------------------------------------------------------------


def test_constant_deceleration_model() -> None:
    m = ConstantDeceleration(2.0)
    assert m.time_s(1.0) == pytest.approx(0.5)
    assert m.distance_m(1.0) == pytest.approx(0.25)
    assert m.distance_m(-1.0) == pytest.approx(0.0)
    assert float(m.max_speed(separation=2.0, v_h=1.6, t_r=0.1, c=0.3)) == pytest.approx(
        float(max_robot_speed(separation=2.0, v_h=1.6, t_r=0.1, a_stop=2.0, c=0.3)))
    with pytest.raises(ValueError, match="deceleration must be > 0"):
        ConstantDeceleration(0.0)


TABLE = dict(speeds_m_s=(0.5, 1.0, 2.0), times_s=(0.2, 0.35, 0.3), distances_m=(0.05, 0.18, 0.6))


@pytest.mark.parametrize("interp", ["step", "linear"])
def test_table_never_below_the_table(interp: str) -> None:
    m = StoppingTable(**TABLE, interpolation=interp)  # type: ignore[arg-type]
    v = np.linspace(0.0, 3.0, 3001)
    t, s = m.time_s(v), m.distance_m(v)
    for vk, tk, sk in zip(TABLE["speeds_m_s"], (0.2, 0.35, 0.35), TABLE["distances_m"],
                          strict=True):
        at_or_above = v >= vk
        assert np.all(t[at_or_above] >= tk - 1e-12)  # (0.3 at 2.0 raised to 0.35: monotone)
        assert np.all(s[at_or_above] >= sk - 1e-12)
    assert np.all(np.diff(t) >= -1e-12) and np.all(np.diff(s) >= -1e-12)
    assert m.time_s(0.0) == pytest.approx(0.2)  # below the first entry: the first entry
    assert m.distance_m(4.0) == pytest.approx(0.6 * 4)  # quadratic beyond the last
    assert m.time_s(4.0) == pytest.approx(0.35 * 2)


def test_table_step_uses_the_next_higher_entry() -> None:
    m = StoppingTable(**TABLE)  # type: ignore[arg-type]
    assert m.distance_m(0.51) == pytest.approx(0.18)
    assert m.distance_m(1.0) == pytest.approx(0.18)
    assert StoppingTable(**TABLE, interpolation="linear").distance_m(0.75) == pytest.approx(
        0.115)


@settings(max_examples=50, deadline=None)
@given(sep=st.floats(0.0, 6.0), v_h=st.floats(0.0, 2.5), t_r=st.floats(0.0, 0.4),
       interp=st.sampled_from(["step", "linear"]))
def test_table_max_speed_inverts_the_law(sep: float, v_h: float, t_r: float,
                                         interp: str) -> None:
    m = StoppingTable(**TABLE, interpolation=interp)  # type: ignore[arg-type]
    c, zd = 0.2, 0.05

    def s_p(v: float) -> float:
        return float(protective_separation_distance(
            v_h=v_h, v_r=v, t_r=t_r, t_s=m.time_s(v), s_s=m.distance_m(v), c=c, z_d=zd,
            z_r=0.0))

    v = float(m.max_speed(separation=sep, v_h=v_h, t_r=t_r, c=c, z_d=zd))
    assert v >= 0.0
    if v > 0.0:
        assert s_p(v) <= sep + 1e-9
    else:
        assert s_p(0.0) >= sep - 1e-9 or s_p(1e-6) > sep - 1e-9
    if t_r > 0.0 or v_h > 0.0:
        assert s_p(v + 1e-6) > sep - 1e-9  # the largest such speed


def test_table_max_speed_vectorised_shape() -> None:
    m = StoppingTable(**TABLE)  # type: ignore[arg-type]
    out = m.max_speed(separation=np.full((3, 4), 2.0), v_h=1.6, t_r=0.1, c=0.2)
    assert out.shape == (3, 4)
    assert float(m.max_speed(separation=2.0, v_h=1.6, t_r=0.1, c=0.2)) == pytest.approx(
        out[0, 0])


@pytest.mark.parametrize(("kwargs", "text"), [
    (dict(speeds_m_s=(1.0,), times_s=(0.1,), distances_m=(0.1,)), "same length >= 2"),
    (dict(speeds_m_s=(1.0, 2.0), times_s=(0.1,), distances_m=(0.1, 0.2)), "same length"),
    (dict(speeds_m_s=(1.0, 1.0), times_s=(0.1, 0.2), distances_m=(0.1, 0.2)),
     "strictly increasing"),
    (dict(speeds_m_s=(0.0, 1.0), times_s=(0.1, 0.2), distances_m=(0.1, 0.2)), "> 0"),
    (dict(speeds_m_s=(1.0, 2.0), times_s=(-0.1, 0.2), distances_m=(0.1, 0.2)), ">= 0"),
    (dict(speeds_m_s=(1.0, 2.0), times_s=(0.1, 0.2), distances_m=(0.1, 0.2),
          interpolation="cubic"), "interpolation must be"),
])
def test_table_rejects_bad_tables(kwargs: dict, text: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError, match=text):
        StoppingTable(**kwargs)


# ---------------------------------------------------------------- the robot stops as one

def _sp_scaled(m: StoppingModel, f: float, *, u: float, peak: float, v_h: float, t_r: float,
               c: float, z_d: float) -> float:
    """S_p when the robot runs at fraction f and stops along its path: the robot's T_s at
    its fastest point f*peak, the point's share u/peak of that point's distance."""
    w = f * peak
    return float(v_h * (t_r + m.time_s(w)) + f * u * t_r + (u / peak) * m.distance_m(w)
                 + c + z_d)


@settings(max_examples=60, deadline=None)
@given(sep=st.floats(0.5, 5.0), v_h=st.floats(0.0, 2.0), t_r=st.floats(0.01, 0.3),
       u=st.floats(0.01, 2.0), extra=st.floats(0.0, 2.0),
       model=st.sampled_from(["constant", "step", "linear"]))
def test_max_fraction_puts_the_robot_on_the_protective_distance(
        sep: float, v_h: float, t_r: float, u: float, extra: float, model: str) -> None:
    m: StoppingModel = (ConstantDeceleration(2.5) if model == "constant"
                        else StoppingTable(**TABLE, interpolation=model))  # type: ignore[arg-type]
    peak = u + extra
    kw = dict(v_h=v_h, t_r=t_r, c=0.3, z_d=0.05)
    f = float(m.max_fraction(separation=sep, z_r=0.0, point_speed=u, peak_speed=peak, **kw))
    assert 0.0 <= f <= 1.0
    if 0.0 < f < 1.0:
        assert _sp_scaled(m, f, u=u, peak=peak, **kw) <= sep + 1e-6
        assert _sp_scaled(m, min(f + 1e-4, 1.0), u=u, peak=peak, **kw) > sep - 1e-6
    if f == 1.0:
        assert _sp_scaled(m, 1.0, u=u, peak=peak, **kw) <= sep + 1e-6


def test_max_fraction_closed_form_matches_the_bisection() -> None:
    m = ConstantDeceleration(3.0)
    rng = np.random.default_rng(4)
    kw = dict(separation=rng.uniform(0.5, 4.0, 500), v_h=1.6, t_r=0.1, c=0.85, z_d=0.1,
              z_r=0.001, point_speed=rng.uniform(0.01, 1.5, 500))
    peak = kw["point_speed"] + rng.uniform(0.0, 1.5, 500)  # type: ignore[operator]
    closed = m.max_fraction(peak_speed=peak, **kw)  # type: ignore[arg-type]
    generic = StoppingModel.max_fraction(m, peak_speed=peak, **kw)  # type: ignore[arg-type]
    assert np.allclose(closed, generic, atol=1e-6)


def test_a_slow_point_of_a_fast_robot_is_limited_by_the_robot_stopping_time() -> None:
    m = ConstantDeceleration(3.0)
    kw = dict(separation=1.6, v_h=1.6, t_r=0.1, c=0.85, z_d=0.1, z_r=0.0, point_speed=0.15)
    alone = float(m.max_fraction(peak_speed=0.15, **kw))  # the point stops on its own
    in_robot = float(m.max_fraction(peak_speed=1.5, **kw))  # the tool moves at 1.5 m/s
    assert alone == 1.0
    # the person walks on for the whole stop of the arm (0.5 s at full speed): slow down
    assert in_robot < 0.8
    # and with equal speeds it is the single-point law
    v = float(m.max_speed(separation=1.6, v_h=1.6, t_r=0.1, c=0.85, z_d=0.1))
    same = float(m.max_fraction(**{**kw, "point_speed": 1.5}, peak_speed=1.5))
    assert same == pytest.approx(min(v / 1.5, 1.0), rel=1e-9)
