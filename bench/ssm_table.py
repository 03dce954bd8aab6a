"""`python -m bench.ssm_table` (`make bench-ssm`): every scenario under every strategy.

Runs each `tests/scenarios/*.yaml` through the simulated cell (`config/sim-oracle.yaml`,
fast mode, the daemon's own loop) with `cellguard`, `zones` and `link-origins`, and
prints one table: ground-truth violations and collisions, robot cycles completed and the
mean commanded speed fraction, with totals and the acceptance checks (cellguard: zero
violations and collisions everywhere; >= 1.3x the cycles of zones; >= link-origins).

Options: `--config FILE`, `--scenarios DIR`, `--only NAME[,NAME]`, `--jobs N` (processes),
`--set KEY=VALUE` (config override, repeatable), `--seed N` (every scenario with this seed
instead of its own: other noise, dropouts and sensor flaws).
Exit 1 when a check fails. Not part of `python -m bench` (it takes minutes).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

IN_ALL = False  # `python -m bench` skips this module
STRATEGIES = ("cellguard", "zones", "link-origins")
ROOT = Path(__file__).resolve().parent.parent


def _override(cfg: Any, sets: tuple[str, ...]) -> Any:
    """A copy of `cfg` with dotted `key=value` overrides (YAML values), validated."""
    import yaml

    from daemon.config.cell import CellConfig

    data = cfg.model_dump()
    for item in sets:
        key, _, value = item.partition("=")
        node = data
        *parents, leaf = key.split(".")
        for k in parents:
            node = node[k]
        node[leaf] = yaml.safe_load(value)
    return CellConfig.model_validate(data)


def run_one(config: str, scenario_path: str, strategy: str,
            sets: tuple[str, ...] = (), seed: int | None = None) -> dict[str, Any]:
    """Metrics of one scenario under one strategy (fast, simulated clock)."""
    import logging

    from daemon.config import load_config
    from daemon.simulation import run_simulation, with_strategy
    from drivers.sim.scenario import load_scenario

    cfg = with_strategy(_override(load_config(config), sets), strategy)
    sc = load_scenario(scenario_path)
    if seed is not None:
        sc = sc.model_copy(update={"seed": seed})
    t0 = time.perf_counter()
    logging.disable(logging.WARNING)  # state-change warnings would drown the table
    try:
        m = run_simulation(cfg, sc).metrics
    finally:
        logging.disable(logging.NOTSET)
    return {"scenario": sc.name, "strategy": strategy, "wall_s": time.perf_counter() - t0, **m}


def table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<24} {'strategy':<13} {'violations':>10} {'collisions':>10} "
            f"{'cycles':>7} {'mean frac':>9} {'min sep m':>9} {'margin m':>8}")
    out = [head, "-" * len(head)]
    for r in rows:
        sep, margin = r.get("min_separation_m"), r.get("min_approach_margin_m")
        sep_txt = "-" if sep is None else f"{sep:.3f}"
        margin_txt = "-" if margin is None else f"{margin:.3f}"
        out.append(f"{r['scenario']:<24} {r['strategy']:<13} {r['violations']:>10} "
                   f"{r['collisions']:>10} {r['robot_cycles_completed']:>7} "
                   f"{r['mean_speed_fraction']:>9.3f} {sep_txt:>9} {margin_txt:>8}")
    out.append("-" * len(head))
    for s in STRATEGIES:
        mine = [r for r in rows if r["strategy"] == s]
        if not mine:
            continue
        mean = sum(r["mean_speed_fraction"] for r in mine) / len(mine)
        margins = [r["min_approach_margin_m"] for r in mine
                   if r.get("min_approach_margin_m") is not None]
        worst = f"{min(margins):.3f}" if margins else "-"
        out.append(f"{'TOTAL':<24} {s:<13} {sum(r['violations'] for r in mine):>10} "
                   f"{sum(r['collisions'] for r in mine):>10} "
                   f"{sum(r['robot_cycles_completed'] for r in mine):>7} {mean:>9.3f} "
                f"{'':>9} {worst:>8}")
    return "\n".join(out)


def checks(rows: list[dict[str, Any]]) -> list[tuple[str, bool]]:
    by = {s: [r for r in rows if r["strategy"] == s] for s in STRATEGIES}
    cycles = {s: sum(r["robot_cycles_completed"] for r in by[s]) for s in STRATEGIES}
    cg = by["cellguard"]
    return [
        ("cellguard: zero violations in every scenario", all(r["violations"] == 0 for r in cg)),
        ("cellguard: zero collisions in every scenario", all(r["collisions"] == 0 for r in cg)),
        (f"cellguard cycles {cycles['cellguard']} >= 1.3 x zones {cycles['zones']}",
         cycles["cellguard"] >= 1.3 * cycles["zones"]),
        (f"cellguard cycles {cycles['cellguard']} >= link-origins {cycles['link-origins']}",
         cycles["cellguard"] >= cycles["link-origins"]),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ssm_table", description=__doc__)
    ap.add_argument("--config", default=str(ROOT / "config" / "sim-oracle.yaml"))
    ap.add_argument("--scenarios", default=str(ROOT / "tests" / "scenarios"))
    ap.add_argument("--only", help="comma-separated scenario file stems")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key, e.g. safety.intrusion_distance_m=0.2")
    ap.add_argument("--seed", type=int, help="run every scenario with this seed")
    args = ap.parse_args(argv)
    paths = sorted(Path(args.scenarios).glob("*.yaml"))
    if args.only:
        keep = set(args.only.split(","))
        paths = [p for p in paths if p.stem in keep]
    sets = tuple(args.set)
    jobs = [(args.config, str(p), s, sets, args.seed) for p in paths for s in STRATEGIES]
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            rows = list(pool.map(run_one, *zip(*jobs, strict=True)))
    else:
        rows = [run_one(*j) for j in jobs]
    print(table(rows))
    ok = True
    for text, passed in checks(rows) if rows else []:
        print(f"[{'ok' if passed else 'FAIL'}] {text}")
        ok &= passed
    print(f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
