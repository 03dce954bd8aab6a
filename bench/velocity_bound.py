"""`python -m bench velocity_bound`: does the monitored human speed bound the true speed?

Runs every scenario of `tests/scenarios/` through the simulated cell (default
`config/sim-oracle.yaml`, the daemon's own loop and tracker, fast mode) and, every safety
cycle, pairs each confirmed, non-coasting tracked person with the nearest true person
(within 0.5 m). For each pair it takes the true and the estimated speed toward the robot
base axis (horizontal, m/s, clipped at 0) and the tracker's velocity sigma, and reports
how often, and by how much at worst, the true directed speed exceeds

* the ISO 13855 constant (1.6 m/s), and the default law's max(1.6, v_est), and
* the monitored bound max(floor, v_est + k * sigma_v) (`safety.use_measured_human_speed`)

for a few floors and k. Per scenario it prints the velocity RMS error and the 2-sigma
coverage. Informational (exit 0); `--min-coverage` makes it a check.

    python -m bench velocity_bound [--config FILE] [--scenarios DIR]
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FLOORS = (0.5, 1.0)
KS = (0.0, 1.0, 2.0, 3.0)


def samples(config: str, scenario_dir: str) -> dict[str, np.ndarray]:
    """Per scenario, rows (true directed, estimated directed, sigma_v, |velocity error|)."""
    from daemon.config import load_config
    from daemon.simulation import step_cycles
    from drivers.sim.scenario import load_scenario

    cfg = load_config(config)
    out: dict[str, np.ndarray] = {}
    for path in sorted(Path(scenario_dir).glob("*.yaml")):
        sc = load_scenario(path)
        rows: list[tuple[float, float, float, float]] = []
        for world, report in step_cycles(cfg, sc):
            truth = world.people
            if not truth:
                continue
            true_xy = np.array([tp.position_m[:2] for tp in truth])
            for p in report.snapshot.people:
                if not (p.confirmed and p.velocity_measured):
                    continue
                pos = np.array(p.position_m[:2])
                d = np.linalg.norm(true_xy - pos, axis=1)
                i = int(np.argmin(d))
                if d[i] > 0.5:
                    continue
                u = -pos / max(float(np.linalg.norm(pos)), 1e-6)  # toward the base axis
                v_true = np.asarray(truth[i].velocity_m_s[:2])
                v_est = np.asarray(p.velocity_m_s[:2])
                rows.append((max(float(v_true @ u), 0.0), max(float(v_est @ u), 0.0),
                             float(p.velocity_sigma_m_s),
                             float(np.linalg.norm(v_est - v_true))))
        out[sc.name] = np.array(rows).reshape(-1, 4)
    return out


def report(per: dict[str, np.ndarray]) -> tuple[str, float]:
    """The text, and the lowest coverage of the bound at floor 1.0, k = 2."""
    a = np.concatenate([r for r in per.values() if len(r)])
    v_true, v_est, sig = a[:, 0], a[:, 1], a[:, 2]
    lines = [f"{len(a)} samples; velocity sigma median {np.median(sig):.3f} m/s; "
             f"velocity error RMS {math.sqrt(float(np.mean(a[:, 3] ** 2))):.3f} m/s, "
             f"max {a[:, 3].max():.3f} m/s"]
    head = f"{'bound':<26} {'covered':>8} {'worst deficit m/s':>18} {'mean bound m/s':>15}"
    lines += [head, "-" * len(head)]

    def row(name: str, bound: np.ndarray) -> float:
        deficit = v_true - bound
        cov = float(np.mean(deficit <= 0.0))
        lines.append(f"{name:<26} {cov:>8.4f} {max(float(deficit.max()), 0.0):>18.3f} "
                     f"{float(bound.mean()):>15.3f}")
        return cov

    row("ISO constant 1.6", np.full_like(v_true, 1.6))
    row("max(1.6, v) (default law)", np.maximum(1.6, v_est))
    key = 1.0
    for floor in FLOORS:
        for k in KS:
            cov = row(f"max({floor}, v + {k:g} sigma)", np.maximum(floor, v_est + k * sig))
            if floor == 1.0 and k == 2.0:
                key = cov
    lines.append("")
    lines.append(f"{'scenario':<24} {'n':>6} {'RMS m/s':>8} {'max m/s':>8} {'|e|<=2 sigma':>12}")
    for name, r in per.items():
        if not len(r):
            continue
        lines.append(f"{name:<24} {len(r):>6} {math.sqrt(float(np.mean(r[:, 3] ** 2))):>8.3f} "
                     f"{r[:, 3].max():>8.3f} {float(np.mean(r[:, 3] <= 2 * r[:, 2])):>12.4f}")
    return "\n".join(lines), key


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench velocity_bound")
    ap.add_argument("--config", default=str(ROOT / "config" / "sim-oracle.yaml"))
    ap.add_argument("--scenarios", default=str(ROOT / "tests" / "scenarios"))
    ap.add_argument("--min-coverage", type=float, default=0.0,
                    help="exit 1 if max(1.0, v + 2 sigma) covers less than this fraction")
    args = ap.parse_args(list(argv) if argv is not None else [])
    t0 = time.perf_counter()
    logging.disable(logging.WARNING)
    try:
        per = samples(args.config, args.scenarios)
    finally:
        logging.disable(logging.NOTSET)
    text, key = report(per)
    print(text)
    print(f"({len(per)} scenarios in {time.perf_counter() - t0:.0f} s)")
    return 1 if key < args.min_coverage else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
