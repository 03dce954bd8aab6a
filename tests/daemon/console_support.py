"""Helpers for the console tests: cycle reports, a fake clock, pty and socket terminals."""

from __future__ import annotations

import json
import os
import select
import socket
import time
from typing import Any

from daemon.config.console import ConsoleConfig
from daemon.console.pin import hash_pin
from daemon.status import CycleReport, StatusBoard
from safety.faults import ReasonCode
from safety.types import (
    CellState,
    Command,
    Health,
    Person,
    Reason,
    RobotState,
    Snapshot,
    SourceStatus,
)

PIN = "4711-ok"
PIN_HASH = hash_pin(PIN, ln=10, r=8, p=1)  # cheap parameters: ~1 ms per check
T0_NS = 5_000_000_000


class FakeClock:
    """Monotonic seconds and ns, advanced by hand."""

    def __init__(self, t_s: float = 100.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s

    def ns(self) -> int:
        return int(self.t_s * 1e9)

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


def config(**over: Any) -> ConsoleConfig:
    base: dict[str, Any] = {"enabled": True, "pin_hash": PIN_HASH, "idle_timeout_s": 60.0,
                            "login_backoff_s": 1.0, "login_backoff_max_s": 8.0,
                            "lockout_s": 120.0, "login_max_failures": 3,
                            "commands_per_s": 1000.0, "command_burst": 100,
                            "input_bytes_per_s": 1e6, "write_timeout_s": 0.5,
                            "reopen_backoff_s": 0.05, "reopen_backoff_max_s": 0.2,
                            "watch_interval_s": 0.1}
    base.update(over)
    if "socket_path" not in base and "serial_url" not in base:
        base["serial_url"] = "loop://"
    return ConsoleConfig(**base)


def report(cycle: int = 1, *, t_ns: int = T0_NS, state: CellState = CellState.RUNNING,
           fraction: float = 1.0, reasons: tuple[Reason, ...] = (), stop: bool | None = None,
           people: tuple[Person, ...] = (), detail: dict[str, Any] | None = None,
           sources: tuple[SourceStatus, ...] | None = None, overruns: int = 0,
           robot: RobotState | None = None) -> CycleReport:
    if sources is None:
        sources = (
            SourceStatus("radar0", "radar", True, Health.OK, 0.02, "", 1, 100 * cycle),
            SourceStatus("depth0", "depth", False, Health.STALE, 0.9, "no frame for 0.90 s",
                         3, 20 * cycle),
        )
    if robot is None:
        robot = RobotState(t_ns=t_ns - 2_000_000, q_rad=(0.0, -1.57, 1.57, 0.0, 1.57, 0.0),
                           qd_rad_s=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    snap = Snapshot(now_ns=t_ns, sources=sources, people=people, robot=robot,
                    robot_health=Health.OK)
    cmd = Command(t_ns=t_ns, fraction=fraction, stop=(fraction == 0.0) if stop is None else stop,
                  reasons=reasons)
    return CycleReport(cycle=cycle, t_ns=t_ns, state=state, snapshot=snap, command=cmd,
                       latency_s=0.012, cycle_time_s=0.003, overruns=overruns,
                       detail=detail or {})


# the limiting pair as safety.law publishes it
SSM_DETAIL = {"person_id": 7, "link": "forearm", "separation_m": 1.20, "S_p": 1.05,
              "S_h": 0.48, "S_r": 0.10, "S_s": 0.12, "C": 0.20, "Z_d": 0.10, "Z_r": 0.05,
              "v_h": 1.6, "v_r": 0.5, "t_r": 0.2, "v_max": 0.42, "v_r_unscaled": 0.6,
              "unscaled_known": True, "fraction": 0.84, "term": "S_h", "pairs": 14}


def people_one() -> tuple[Person, ...]:
    return (Person(track_id=7, t_ns=T0_NS, position_m=(1.0, 0.5, 0.9),
                   velocity_m_s=(-0.3, 0.4, 0.0), velocity_measured=True,
                   sources=("depth0", "radar0"), seen_by=("radar0",)),)


def reset_pending_report(cycle: int = 1) -> CycleReport:
    return report(cycle, state=CellState.STOPPED, fraction=0.0,
                  reasons=(Reason(ReasonCode.RESET_REQUIRED.value),))


def filled_board() -> StatusBoard:
    board = StatusBoard()
    board.config_summary = {"sha256": "ab" * 32, "cell": "test-cell", "path": "c.yaml"}
    board.publish(report(people=people_one(), detail={"ssm": SSM_DETAIL}, fraction=0.84,
                         reasons=(Reason(ReasonCode.SSM_LIMIT.value, "track 7 forearm"),)))
    return board


class Terminal:
    """The technician's side of a byte pipe (pty master fd or a socket)."""

    def __init__(self, fd: int | None = None, sock: socket.socket | None = None) -> None:
        self.fd = fd
        self.sock = sock
        self.buf = bytearray()

    def fileno(self) -> int:
        if self.sock is not None:
            return self.sock.fileno()
        assert self.fd is not None
        return self.fd

    def send(self, data: bytes | str) -> None:
        raw = data.encode() if isinstance(data, str) else data
        if self.sock is not None:
            self.sock.sendall(raw)
        else:
            assert self.fd is not None
            while raw:
                n = os.write(self.fd, raw)
                raw = raw[n:]

    def _recv(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.fileno()], [], [], timeout_s)
        if not r:
            return b""
        try:
            if self.sock is not None:
                return self.sock.recv(65536)
            assert self.fd is not None
            return os.read(self.fd, 65536)
        except OSError:
            return b""

    def expect(self, marker: str, timeout_s: float = 10.0) -> str:
        """Read until `marker` appears; returns (and consumes) everything up to and
        including it. Raises AssertionError with what was read on timeout."""
        m = marker.encode()
        deadline = time.monotonic() + timeout_s
        while m not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out waiting for {marker!r}; got {bytes(self.buf)!r}")
            self.buf += self._recv(min(left, 0.2))
        i = self.buf.index(m) + len(m)
        out = bytes(self.buf[:i]).decode("utf-8", "replace")
        del self.buf[:i]
        return out

    def expect_prompt(self, timeout_s: float = 10.0) -> str:
        """Read up to and including the next prompt (`cellguard> ` or `cellguard# `)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for m in (b"\ncellguard> ", b"\ncellguard# "):
                if m in self.buf:
                    i = self.buf.index(m) + len(m)
                    out = bytes(self.buf[:i]).decode("utf-8", "replace")
                    del self.buf[:i]
                    return out
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out waiting for a prompt; got {bytes(self.buf)!r}")
            self.buf += self._recv(min(left, 0.2))

    def command(self, line: str, timeout_s: float = 10.0) -> str:
        """Send `line` + CR and return everything up to and including the next prompt."""
        self.send(line + "\r")
        return self.expect_prompt(timeout_s)

    def json(self, line: str, timeout_s: float = 10.0) -> dict[str, Any]:
        """Run `line --json` and parse the JSON answer."""
        return parse_json_answer(self.command(line + " --json", timeout_s))


def parse_json_answer(text: str) -> dict[str, Any]:
    for raw in text.replace("\r", "").split("\n"):
        if raw.startswith("{"):
            obj: dict[str, Any] = json.loads(raw)
            return obj
    raise AssertionError(f"no JSON line in {text!r}")
