"""Reason codes carried in every `Command`: why the speed is what it is.

Faults are values, not exceptions. Codes are stable strings: the console, the event
log and the metrics use them verbatim.
"""

from __future__ import annotations

import enum


class ReasonCode(enum.StrEnum):
    """Why a command limits (or does not limit) the robot's speed."""

    CLEAR = "CLEAR"  # nothing limits: full speed
    STARTING = "STARTING"  # initial state: stop until every required input is healthy
    SOURCE_STALE = "SOURCE_STALE"  # a source's newest data is older than its max age
    SOURCE_FAULT = "SOURCE_FAULT"  # a source is faulted (bad frames, device error)
    OPTIONAL_SOURCE_DOWN = "OPTIONAL_SOURCE_DOWN"  # optional source unhealthy: capped
    ROBOT_STALE = "ROBOT_STALE"  # no fresh robot state
    ROBOT_FAULT = "ROBOT_FAULT"  # robot link down, safety mode not normal, slider mismatch
    UNCOVERED_REGION = "UNCOVERED_REGION"  # part of the monitored area seen by no sensor
    SSM_LIMIT = "SSM_LIMIT"  # a (person, link) pair limits the speed
    SSM_STOP = "SSM_STOP"  # a person is inside the protective distance of a stopped robot
    RESTART_DELAY = "RESTART_DELAY"  # clear, but holding for the restart delay
    RAMP_UP = "RAMP_UP"  # clear, increasing at the configured rate
    RESET_REQUIRED = "RESET_REQUIRED"  # manual restart: waiting for an explicit reset
    OVERRUN = "OVERRUN"  # consecutive safety-cycle overruns
    SHUTDOWN = "SHUTDOWN"  # daemon stopping (SIGTERM/SIGINT)
    INTERNAL_ERROR = "INTERNAL_ERROR"  # an exception in the decision: stop
    ZONE_STOP = "ZONE_STOP"  # zones baseline: someone inside the stop radius
    ZONE_SLOW = "ZONE_SLOW"  # zones baseline: someone inside the slow radius


class PerceptionUnavailable(RuntimeError):
    """A perceiver cannot judge this frame yet (e.g. no robot state to tell the arm from a
    person). The loop makes the source FAULT with this reason until a frame perceives again
    and logs it once per reason, without a traceback."""
