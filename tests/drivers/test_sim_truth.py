"""The ground-truth judge of simulated runs: the robot's own stopping time counts."""

from __future__ import annotations

import pytest

from drivers.sim.robot_program import SimRobot
from drivers.sim.scenario import PersonScript
from drivers.sim.truth import judge
from drivers.sim.world import World

DT = 0.002


def _at_full_speed(robot: SimRobot, seconds: float = 2.5) -> None:
    robot.set_slider(1.0)
    for _ in range(round(seconds / DT)):
        robot.step(DT)


def test_stopping_time_is_how_long_the_robot_takes_to_halt() -> None:
    robot = SimRobot()
    _at_full_speed(robot)
    assert robot.speed_scale == 1.0 and robot.moving
    predicted = robot.stopping_time_s
    robot.set_slider(0.0)
    t = 0.0
    while robot.moving and t < 3.0:
        robot.step(DT)
        t += DT
    assert not robot.moving
    # an instantaneous prediction: the fastest point's unscaled speed changes along the
    # path while braking, and with it the braking rate
    assert t == pytest.approx(predicted, rel=0.3)
    assert robot.stopping_time_s == 0.0


def _walker_at(robot: SimRobot, start_x: float, to_x: float, speed: float) -> World:
    """`robot` at full speed and one person walking along x toward its base."""
    _at_full_speed(robot)
    walker = PersonScript(name="a", start_m=(start_x, 0.0),
                          path=({"to_m": (to_x, 0.0), "speed_m_s": speed},))  # type: ignore[arg-type]
    return World(robot, people=(walker,))


class _SlowToStop(SimRobot):
    """The same robot, but its stop takes `t_stop_s` whatever its speed."""

    t_stop_s = 0.0

    @property
    def stopping_time_s(self) -> float:
        return self.t_stop_s


def test_judge_counts_the_robot_stopping_time() -> None:
    # A person walking at the robot: the longer the robot takes to stop, the farther the
    # person walks meanwhile, so the protective distance grows with T_s and a separation
    # that was enough becomes a violation.
    robot = _SlowToStop()
    world = _walker_at(robot, 1.6, 0.0, 1.5)
    world.step(0.1)
    robot.t_stop_s = 0.0
    quick = judge(world, 0.1)
    robot.t_stop_s = 0.5
    slow = judge(world, 0.1)
    assert quick.separation_m == slow.separation_m
    assert slow.protective_m >= quick.protective_m + 1.0 * 0.5  # v_h >= 1 m/s toward it
    assert slow.margin_m < quick.margin_m


def test_approach_margin_counts_only_links_moving_toward_a_person() -> None:
    robot = SimRobot()
    world = _walker_at(robot, 1.8, 0.9, 1.0)
    samples = []
    for _ in range(100):
        world.step(0.02)
        samples.append(judge(world, 0.1))
    approaching = [s for s in samples if s.approach_margin_m != float("inf")]
    assert approaching and len(approaching) < len(samples)  # links come and go
    assert all(s.approach_margin_m >= s.margin_m for s in samples)
    assert all((s.approach_margin_m < 0.0) == s.violation for s in samples)
    robot.set_slider(0.0)
    for _ in range(100):
        world.step(0.02)
    assert not robot.moving and judge(world, 0.1).approach_margin_m == float("inf")
