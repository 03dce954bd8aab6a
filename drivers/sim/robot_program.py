"""The simulated UR arm: a cyclic joint-space pick-and-place program run at a speed scale.

Program time tau advances at d(tau)/dt = speed_scale, so throughput depends on the
commanded fraction. The speed scale follows the slider like a real controller: an
increase ramps, a decrease brakes with the fastest link point decelerating at
`stop_decel_m_s2` (joint-space time scaling stops every point in the same time).
Angles in rad, times in s, positions in the cell frame.
"""

from __future__ import annotations

import math

import numpy as np

from safety.robot_model import UR_DH, Capsules, joint_frames, link_capsules
from safety.types import RobotMode, SafetyMode

# Default program for the UR5e-sized arms: pick on the robot's -y side, place on +y.
DEFAULT_PROGRAM: tuple[tuple[float, ...], ...] = (
    (-0.9, -1.75, 1.75, -1.57, -1.57, 0.0),   # above pick
    (-0.9, -1.45, 2.05, -2.17, -1.57, 0.0),   # pick (down)
    (-0.9, -1.75, 1.75, -1.57, -1.57, 0.0),   # above pick
    (0.9, -1.75, 1.75, -1.57, -1.57, 0.0),    # above place
    (0.9, -1.45, 2.05, -2.17, -1.57, 0.0),    # place (down)
    (0.9, -1.75, 1.75, -1.57, -1.57, 0.0),    # above place
)
DWELL_AT = frozenset({1, 4})  # waypoint indices with a gripper dwell


class SimRobot:
    """A UR arm moving through `program` (joint waypoints) cyclically.

    `joint_speed_rad_s` is the peak joint speed at scale 1, `dwell_s` the gripper time at
    pick and place, `ramp_up_per_s` the slider's increase rate, `stop_decel_m_s2` the
    braking deceleration of the fastest link point. `t_cell_base` (4x4) places the base.
    """

    def __init__(
        self,
        model: str = "UR5e",
        t_cell_base: np.ndarray | None = None,
        program: tuple[tuple[float, ...], ...] = DEFAULT_PROGRAM,
        joint_speed_rad_s: float = 1.6,
        dwell_s: float = 0.3,
        ramp_up_per_s: float = 2.0,
        stop_decel_m_s2: float = 3.0,
        tool: tuple[tuple[tuple[float, float, float], tuple[float, float, float], float], ...]
        = (((0.0, 0.0, 0.0), (0.0, 0.0, 0.15), 0.06),),
    ) -> None:
        self.model = model
        self.dh = UR_DH[model]
        self.t_cell_base = np.eye(4) if t_cell_base is None else np.asarray(t_cell_base, float)
        self.program = np.asarray(program, dtype=np.float64)
        self.tool = tool
        self.dwell_s = dwell_s
        self.ramp_up_per_s = ramp_up_per_s
        self.stop_decel_m_s2 = stop_decel_m_s2
        n = len(self.program)
        self._seg_dur = np.empty(n)
        for i in range(n):
            dq = np.abs(self.program[(i + 1) % n] - self.program[i]).max()
            # smoothstep profile: peak speed 1.5 * dq / T
            self._seg_dur[i] = max(1.5 * dq / joint_speed_rad_s, 0.05)
            if i in DWELL_AT:
                self._seg_dur[i] += dwell_s
        self.cycle_time_s = float(self._seg_dur.sum())  # at full speed
        self.tau_s = 0.0  # program time
        self.t_s = 0.0
        self.slider = 0.0  # commanded fraction (the speed slider)
        self.speed_scale = 0.0  # effective factor the robot moves at
        self.speed_scaling = 1.0  # the trajectory limiter (UR `speed_scaling`)
        self.robot_mode = int(RobotMode.RUNNING)
        self.safety_mode = int(SafetyMode.NORMAL)
        self.cycles_completed = 0
        self._steps = 0
        self.q_rad, dq_dtau = self._at(0.0)
        self.qd_rad_s = np.zeros(6)
        self._peak_point_speed = self._point_speed_unscaled(self.q_rad, dq_dtau)

    # -- commands ----------------------------------------------------------------------
    def set_slider(self, fraction: float) -> None:
        """Set the speed slider (UR clamps to [0, 1]; NaN is refused as 0)."""
        if not math.isfinite(fraction):
            fraction = 0.0
        self.slider = min(1.0, max(0.0, fraction))

    def protective_stop(self) -> None:
        """Enter protective stop: the arm brakes to standstill and stays there."""
        self.safety_mode = int(SafetyMode.PROTECTIVE_STOP)

    def clear_protective_stop(self) -> None:
        self.safety_mode = int(SafetyMode.NORMAL)

    # -- motion ------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the robot by `dt_s` seconds of real time."""
        target = self.slider if self.safety_mode == int(SafetyMode.NORMAL) else 0.0
        if self.robot_mode != int(RobotMode.RUNNING):
            target = 0.0
        if target < self.speed_scale:
            self.speed_scale = max(target, self.speed_scale - self._brake_rate_per_s * dt_s)
        else:
            self.speed_scale = min(target, self.speed_scale + self.ramp_up_per_s * dt_s)
        before = int(self.tau_s // self.cycle_time_s)
        self.tau_s += self.speed_scale * dt_s
        self.t_s += dt_s
        if int(self.tau_s // self.cycle_time_s) > before:
            self.cycles_completed += 1
        self.q_rad, dq_dtau = self._at(self.tau_s)
        self.qd_rad_s = dq_dtau * self.speed_scale
        self._steps += 1
        if self._steps % 4 == 0:  # the braking rate needs it only roughly up to date
            self._peak_point_speed = self._point_speed_unscaled(self.q_rad, dq_dtau)

    def _at(self, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and d(q)/d(tau) at program time `tau_s`."""
        tau = tau_s % self.cycle_time_s
        n = len(self.program)
        i = 0
        while i < n - 1 and tau >= self._seg_dur[i]:
            tau -= self._seg_dur[i]
            i += 1
        q0, q1 = self.program[i], self.program[(i + 1) % n]
        move = self._seg_dur[i] - (self.dwell_s if i in DWELL_AT else 0.0)
        if tau < (self.dwell_s if i in DWELL_AT else 0.0):
            return q0.copy(), np.zeros(6)
        if i in DWELL_AT:
            tau -= self.dwell_s
        u = min(max(tau / move, 0.0), 1.0)
        s = 3 * u * u - 2 * u**3
        ds = (6 * u - 6 * u * u) / move
        return q0 + (q1 - q0) * s, (q1 - q0) * ds

    def _point_speed_unscaled(self, q: np.ndarray, dq_dtau: np.ndarray) -> float:
        """Largest speed (m/s) of any capsule end at scale 1, by finite difference."""
        h = 1e-4
        p0 = joint_frames(self.dh, q)[:, :3, 3]
        p1 = joint_frames(self.dh, q + dq_dtau * h)[:, :3, 3]
        return float(np.linalg.norm(p1 - p0, axis=1).max() / h) + 0.2  # + tool margin

    # -- geometry ----------------------------------------------------------------------
    def capsules(self) -> Capsules:
        """The arm's capsules now, in the cell frame."""
        return link_capsules(self.dh, self.q_rad, self.t_cell_base, self.tool)

    def capsules_at(self, q_rad: np.ndarray) -> Capsules:
        return link_capsules(self.dh, q_rad, self.t_cell_base, self.tool)

    @property
    def _brake_rate_per_s(self) -> float:
        """How fast the speed scale falls when braking (1/s): the fastest point brakes at
        stop_decel, d(scale)/dt = -a / v_peak_unscaled, so every point halts together."""
        return self.stop_decel_m_s2 / max(self._peak_point_speed, 1e-3)

    @property
    def stopping_time_s(self) -> float:
        """How long a stop from now takes (s), from the current speed scale."""
        return float(self.speed_scale / self._brake_rate_per_s)

    @property
    def moving(self) -> bool:
        return bool(np.abs(self.qd_rad_s).max() > 1e-4)
