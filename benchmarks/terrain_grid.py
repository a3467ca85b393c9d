"""Choose the terrain grid by measurement: the paper's results and the surface at 10, 12.5 and 15 cm.

``python benchmarks/terrain_grid.py [--seeds N] [--workers N] [--json PATH]``. For each grid it
drives the 2-D and 3-D controllers (``ideal`` sensing, the paper's simulation) over the paper's
ramp under either side and over the paper's rough terrain on tuning seeds (the same surface at
every grid: the rough field is drawn on a fixed 5 cm grid and sampled onto each), measures the
generated surface's RMS height and correlation length, and checks each coarser grid against
10 cm:

* ramp: every final heading error within ±0.05° of 10 cm's, the 3-D cut within 5 points;
* rough: 10 cm's mean |final heading error| inside the coarser grid's 95 % paired-bootstrap CI
  (``scipy.stats.bootstrap`` over seeds, paired), for each controller;
* surface: RMS height and correlation length within 2 % of 10 cm's.

The coarsest grid that holds is the one to use. The figures are in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from zoe_env.leaderboard.suite import SEED_RANGES

GRIDS = (0.10, 0.125, 0.15)
TUNING_SEEDS = SEED_RANGES["tuning"].start
RAMP_TOLERANCE_DEG = 0.05
CUT_TOLERANCE_POINTS = 5.0
SURFACE_TOLERANCE = 0.02


def _episode(task: tuple[float, str, str, int]) -> tuple[float, str, str, int, float, bool]:
    """Return (grid, terrain, controller, seed, final heading error (deg), completed)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from zoe_env import terrain
    from zoe_env.controllers import Kinematic2D, Kinematic3D
    from zoe_env.env import ZoeEnv
    from zoe_env.rollout import run_episode

    grid, kind, controller, seed = task
    if kind == "rough":
        env = ZoeEnv("rough", terrain=terrain.RoughConfig(resolution=grid), sensing="ideal")
    else:
        side = kind.removeprefix("ramp_")
        env = ZoeEnv("ramp", terrain=terrain.RampConfig(side=side, resolution=grid), sensing="ideal")  # type: ignore[arg-type]
    policy = (Kinematic2D if controller == "2d" else Kinematic3D)(dt=env.dt)
    summary = run_episode(env, policy, seed)
    env.close()
    return grid, kind, controller, seed, summary.final_heading_error_deg, summary.completed


def _surface(grid: float, seeds: list[int]) -> tuple[float, float]:
    """Return the mean (RMS height, correlation length) of the rough patch over ``seeds``."""
    from zoe_env import terrain

    cfg = terrain.RoughConfig(resolution=grid)
    rough = cfg.fully_rough()
    stats = [
        terrain.measure_roughness(terrain.generate(cfg, np.random.default_rng(s)).heights[:, rough], grid)
        for s in seeds
    ]
    return float(np.mean([r for r, _ in stats])), float(np.mean([c for _, c in stats]))


def _paired_ci(coarse: np.ndarray, base: np.ndarray) -> tuple[float, float]:
    """Return the 95 % paired-bootstrap CI of mean(coarse) - mean(base) (seeds resampled together)."""
    from scipy import stats

    res = stats.bootstrap(
        (coarse, base),
        lambda a, b, axis=-1: np.mean(a, axis=axis) - np.mean(b, axis=axis),
        paired=True,
        vectorized=True,
        n_resamples=9999,
        confidence_level=0.95,
        method="percentile",
        random_state=np.random.default_rng(0),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def paper_checks(entry: dict[str, Any], ref: dict[str, Any], ref_name: str) -> dict[str, Any]:
    """Return the checks of the paper's results of ``entry`` against ``ref`` (both with "ramp" and
    "rough" as :func:`measure` records them): the ramp's final errors and 3-D cut, and each
    controller's rough mean inside the paired CI (named ``rough_{c}_paired_ci_holds_{ref_name}``)."""
    checks: dict[str, Any] = {}
    sides = ("ramp_left", "ramp_right")
    worst = max(abs(entry["ramp"][s][c] - ref["ramp"][s][c]) for s in sides for c in ("2d", "3d"))
    cut = max(abs(entry["ramp"][s]["cut_pct"] - ref["ramp"][s]["cut_pct"]) for s in sides)
    checks["ramp_final_within_0.05_deg"] = {"worst_deg": worst, "holds": worst <= RAMP_TOLERANCE_DEG}
    checks["ramp_cut_within_5_points"] = {"worst_points": cut, "holds": cut <= CUT_TOLERANCE_POINTS}
    for c in ("2d", "3d"):
        low, high = _paired_ci(
            np.asarray(entry["rough"][c]["per_seed"]), np.asarray(ref["rough"][c]["per_seed"])
        )
        checks[f"rough_{c}_paired_ci_holds_{ref_name}"] = {
            "ci95_of_difference": [low, high],
            "holds": low <= 0.0 <= high,
        }
    return checks


def measure(n_seeds: int = 20, workers: int | None = None) -> dict[str, Any]:
    """Run every episode of the study and return its figures and verdicts."""
    seeds = list(range(TUNING_SEEDS, TUNING_SEEDS + n_seeds))
    tasks = [(g, side, c, 0) for g in GRIDS for side in ("ramp_left", "ramp_right") for c in ("2d", "3d")]
    tasks += [(g, "rough", c, s) for g in GRIDS for c in ("2d", "3d") for s in seeds]
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(_episode, tasks))
    final = {(g, k, c, s): e for g, k, c, s, e, _ in results}
    failed = sorted({(g, k, c, s) for g, k, c, s, _, done in results if not done})
    out: dict[str, Any] = {"seeds": seeds, "grids": {}, "incomplete": [list(f) for f in failed]}
    base = GRIDS[0]
    for g in GRIDS:
        entry: dict[str, Any] = {"ramp": {}, "rough": {}, "checks": {}}
        for side in ("ramp_left", "ramp_right"):
            e2, e3 = final[(g, side, "2d", 0)], final[(g, side, "3d", 0)]
            entry["ramp"][side] = {"2d": e2, "3d": e3, "cut_pct": 100.0 * (1.0 - abs(e3) / abs(e2))}
        for c in ("2d", "3d"):
            errors = np.abs([final[(g, "rough", c, s)] for s in seeds])
            entry["rough"][c] = {"mean_abs_deg": float(errors.mean()), "per_seed": errors.tolist()}
        entry["surface"] = dict(
            zip(("rms_height_m", "correlation_length_m"), _surface(g, seeds), strict=True)
        )
        out["grids"][str(g)] = entry
    ref = out["grids"][str(base)]
    for g in GRIDS[1:]:
        entry = out["grids"][str(g)]
        checks = entry["checks"]
        checks.update(paper_checks(entry, ref, "10cm"))
        for name in ("rms_height_m", "correlation_length_m"):
            rel = entry["surface"][name] / ref["surface"][name] - 1.0
            checks[f"surface_{name}_within_2_pct"] = {"relative": rel, "holds": abs(rel) <= SURFACE_TOLERANCE}
        entry["holds"] = all(v["holds"] for v in checks.values())
    holding = [g for g in GRIDS[1:] if out["grids"][str(g)]["holds"]]
    out["chosen"] = max(holding) if holding else base
    return out


def format_table(out: dict[str, Any]) -> str:
    """Return the study as a text table."""
    lines = [
        f"{'grid m':>7} {'ramp L 2d':>9} {'3d':>7} {'cut %':>6} {'ramp R 2d':>9} {'3d':>7} {'cut %':>6} "
        f"{'rough 2d':>8} {'3d':>6} {'RMS m':>7} {'corr m':>7}"
    ]
    for g, e in out["grids"].items():
        rl, rr = e["ramp"]["ramp_left"], e["ramp"]["ramp_right"]
        lines.append(
            f"{float(g):7.3f} {rl['2d']:+9.3f} {rl['3d']:+7.3f} {rl['cut_pct']:6.1f} {rr['2d']:+9.3f} "
            f"{rr['3d']:+7.3f} {rr['cut_pct']:6.1f} {e['rough']['2d']['mean_abs_deg']:8.3f} "
            f"{e['rough']['3d']['mean_abs_deg']:6.3f} {e['surface']['rms_height_m']:7.4f} "
            f"{e['surface']['correlation_length_m']:7.4f}"
        )
    for g, e in out["grids"].items():
        for name, check in e["checks"].items():
            detail = {k: v for k, v in check.items() if k != "holds"}
            lines.append(f"  [{'ok' if check['holds'] else 'MISS'}] {g} m {name}: {json.dumps(detail)}")
    lines.append(f"chosen: {out['chosen']} m (the coarsest grid that holds every check)")
    if out["incomplete"]:
        lines.append(f"incomplete episodes: {out['incomplete']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the study, print its table and write its JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20, help="rough-terrain tuning seeds per grid (default 20)")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    args = p.parse_args(argv)
    out = measure(args.seeds, args.workers)
    print(format_table(out))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    sys.exit(main())
