"""Cheaper wheel-terrain contact at unchanged physics? Each alternative against the fidelity checks.

``python benchmarks/contact_model.py [--seeds N] [--workers N] [--json PATH]``. Each variant of
the model (the wheels' geometry, MuJoCo's convex-collision settings, a plane for the reference
run's flat heightfield) drives what ``benchmarks/terrain_grid.py`` drives at the shipped grid:
the 2-D and 3-D controllers (``ideal`` sensing) over the paper's ramp under either side, and over
the paper's rough terrain on tuning seeds (``TUNING_BASES["contact"]``), each rough episode with
its reference run (the terrain removed), and the same reference runs under ``rover`` sensing
(the leaderboard's: its calibration errors make the rover turn, and a turn is where two grounds
differ). It is checked against the shipped model with ``terrain_grid``'s rules:

* ramp: every final heading error within ±0.05°, the 3-D cut within 5 points;
* rough: the shipped model's mean |final heading error| inside the variant's 95 % paired
  bootstrap CI, for each controller;
* reference runs, under either sensing: every final heading within ±0.05° of the shipped
  model's (the score is taken against them).

Its cost is the wall time of all its episodes over their simulated time, one worker a core, run
in the same pool as the shipped model's so that the ratio compares like with like. A variant
that holds every check is a candidate for the next suite version; none changes the shipped
model. The figures are in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from terrain_grid import RAMP_TOLERANCE_DEG, paper_checks  # type: ignore[import-not-found]

WHEELS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
WHEEL_RADIUS = 0.325  # m, Table I of the paper (zoe_env.geometry.ZOE.wheel_radius)
WHEEL_HALF_WIDTH = 0.1  # m, the model's cylinder (assets/zoe/README.md)
# name -> (the options and wheel geometry of every run, the reference run's ground: the shipped
# flat heightfield of 0.5 m cells, or a MuJoCo plane)
VARIANTS: dict[str, tuple[dict[str, Any], str]] = {
    "shipped": ({}, "heightfield"),
    "plane_reference": ({}, "plane"),
    "ccd_tolerance_1e-4": ({"ccd_tolerance": 1e-4}, "heightfield"),
    "ccd_tolerance_1e-5": ({"ccd_tolerance": 1e-5}, "heightfield"),
    "ccd_iterations_10": ({"ccd_iterations": 10}, "heightfield"),
    "libccd": ({"nativeccd": False}, "heightfield"),
    "sphere_wheels": ({"wheel": "sphere"}, "heightfield"),
    "ellipsoid_wheels": ({"wheel": "ellipsoid"}, "heightfield"),
}


def _edit(options: dict[str, Any], plane: bool = False) -> Callable[[Any], None]:
    """Return the MjSpec edit of a variant's options (``plane``: the ground a plane, at height 0)."""
    import mujoco

    def edit(spec: Any) -> None:
        for key, value in options.items():
            if key == "wheel":
                for name in WHEELS:
                    geom = spec.geom(name)
                    if value == "sphere":
                        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
                        geom.size = [WHEEL_RADIUS, 0, 0]
                    elif value == "ellipsoid":  # the cylinder's axis is the geom's z
                        geom.type = mujoco.mjtGeom.mjGEOM_ELLIPSOID
                        geom.size = [WHEEL_RADIUS, WHEEL_RADIUS, WHEEL_HALF_WIDTH]
            elif key == "nativeccd":
                if not value:
                    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_NATIVECCD
            else:
                setattr(spec.option, key, value)
        if plane:  # ZoeSim puts a plane ground at the flat map's height
            geom = spec.geom("terrain")
            geom.type = mujoco.mjtGeom.mjGEOM_PLANE
            geom.size = [0.0, 0.0, 1.0]
            geom.hfieldname = ""

    return edit


def _episode(
    task: tuple[str, str, str, int, bool],
) -> tuple[str, str, str, int, bool, float, bool, float, float]:
    """Return the task, its final heading error (deg), completion, simulated and wall seconds."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from zoe_env import sim as sim_module
    from zoe_env import terrain
    from zoe_env.controllers import Kinematic2D, Kinematic3D
    from zoe_env.env import ZoeEnv
    from zoe_env.rollout import run_episode

    variant, kind, controller, seed, reference = task
    options, ground = VARIANTS[variant]
    if kind.startswith("rough"):
        sensing = "rover" if kind == "rough_rover" else "ideal"
        env = ZoeEnv("rough", sensing=sensing, model_edit=_edit(options))
    else:
        ramp = terrain.RampConfig(side=kind.removeprefix("ramp_"))  # type: ignore[arg-type]
        env = ZoeEnv("ramp", terrain=ramp, sensing="ideal", model_edit=_edit(options))
    if reference and ground == "plane":
        backend = env.backend
        assert isinstance(backend, sim_module.SimBackend)
        # the edit the backend builds its reference model with, at its first reference run: a
        # study's variant, not an option of the env
        backend._model_edit = _edit(options, plane=True)
    policy = (Kinematic2D if controller == "2d" else Kinematic3D)(dt=env.dt)
    start = time.perf_counter()
    summary = run_episode(env, policy, seed, reference=reference)
    wall = time.perf_counter() - start
    env.close()
    return (
        variant, kind, controller, seed, reference,
        summary.final_heading_error_deg, summary.completed, summary.time_s, wall,
    )  # fmt: skip


def measure(
    n_seeds: int = 12, workers: int | None = None, variants: list[str] | None = None
) -> dict[str, Any]:
    """Run every variant's episodes and return their figures, costs and checks against the shipped model."""
    from zoe_env.leaderboard.suite import TUNING_BASES

    names = ["shipped", *[v for v in (variants or list(VARIANTS)) if v != "shipped"]]
    seeds = list(range(TUNING_BASES["contact"], TUNING_BASES["contact"] + n_seeds))
    tasks = []
    for v in names:
        tasks += [(v, side, c, 0, False) for side in ("ramp_left", "ramp_right") for c in ("2d", "3d")]
        tasks += [(v, "rough", c, s, ref) for c in ("2d", "3d") for s in seeds for ref in (False, True)]
        tasks += [(v, "rough_rover", c, s, True) for c in ("2d", "3d") for s in seeds]
    order = np.random.default_rng(0).permutation(len(tasks))  # variants interleaved: same machine load
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(_episode, [tasks[i] for i in order]))
    final = {r[:5]: r[5] for r in results}
    out: dict[str, Any] = {"seeds": seeds, "variants": {}}
    for v in names:
        mine = [r for r in results if r[0] == v]
        entry: dict[str, Any] = {
            "options": VARIANTS[v][0],
            "reference_ground": VARIANTS[v][1],
            "incomplete": [list(r[:5]) for r in mine if not r[6]],
            "wall_per_sim_s": sum(r[8] for r in mine) / sum(r[7] for r in mine),
            "ramp": {},
            "rough": {},
            "reference": {},
        }
        for side in ("ramp_left", "ramp_right"):
            e2, e3 = final[(v, side, "2d", 0, False)], final[(v, side, "3d", 0, False)]
            entry["ramp"][side] = {"2d": e2, "3d": e3, "cut_pct": 100.0 * (1.0 - abs(e3) / abs(e2))}
        for c in ("2d", "3d"):
            errors = np.abs([final[(v, "rough", c, s, False)] for s in seeds])
            entry["rough"][c] = {"mean_abs_deg": float(errors.mean()), "per_seed": errors.tolist()}
            entry["reference"][c] = [final[(v, "rough", c, s, True)] for s in seeds]
            entry["reference"][f"{c}_rover"] = [final[(v, "rough_rover", c, s, True)] for s in seeds]
        out["variants"][v] = entry
    return judge(out)


def judge(out: dict[str, Any]) -> dict[str, Any]:
    """Add each variant's cost ratio and its checks against the shipped model to ``out`` (in place)."""
    base = out["variants"]["shipped"]
    failed = {tuple(i[1:]) for i in base["incomplete"]}
    for v in out["variants"]:
        entry = out["variants"][v]
        entry["cost_ratio"] = entry["wall_per_sim_s"] / base["wall_per_sim_s"]
        if v == "shipped":
            continue
        checks: dict[str, Any] = paper_checks(entry, base, "shipped")
        for sensing, keys in (("ideal", ("2d", "3d")), ("rover", ("2d_rover", "3d_rover"))):
            ref = max(
                abs(a - b)
                for c in keys
                for a, b in zip(entry["reference"][c], base["reference"][c], strict=True)
            )
            checks[f"reference_{sensing}_final_within_0.05_deg"] = {
                "worst_deg": ref,
                "holds": ref <= RAMP_TOLERANCE_DEG,
            }
        mine = {tuple(i[1:]) for i in entry["incomplete"]}
        checks["completes_what_the_shipped_model_completes"] = {
            "incomplete": sorted(mine),
            "shipped_incomplete": sorted(failed),
            "holds": mine <= failed,
        }
        entry["checks"] = checks
        entry["holds"] = all(x["holds"] for x in checks.values())
    return out


def format_table(out: dict[str, Any]) -> str:
    """Return the study as one Markdown table."""
    lines = [
        f"{len(out['seeds'])} rough tuning seeds from {out['seeds'][0]}, each with its reference run; "
        "the paper's ramp under either side",
        "",
        "| variant | cost vs shipped | ramp worst Δ (deg) | 3-D cut worst Δ (points) "
        "| rough 2-D mean, CI of Δ | rough 3-D mean, CI of Δ | reference worst Δ, ideal / rover (deg) "
        "| holds |",
        "|---|---:|---:|---:|---|---|---:|---|",
    ]
    for name, e in out["variants"].items():
        if name == "shipped":
            lines.append(
                f"| shipped | 1.00 | - | - | {e['rough']['2d']['mean_abs_deg']:.3f} | "
                f"{e['rough']['3d']['mean_abs_deg']:.3f} | - | - |"
            )
            continue
        c = e["checks"]
        ci2 = c["rough_2d_paired_ci_holds_shipped"]["ci95_of_difference"]
        ci3 = c["rough_3d_paired_ci_holds_shipped"]["ci95_of_difference"]
        lines.append(
            f"| {name} | {e['cost_ratio']:.2f} | {c['ramp_final_within_0.05_deg']['worst_deg']:.3f} | "
            f"{c['ramp_cut_within_5_points']['worst_points']:.1f} | "
            f"{e['rough']['2d']['mean_abs_deg']:.3f} [{ci2[0]:+.3f}, {ci2[1]:+.3f}] | "
            f"{e['rough']['3d']['mean_abs_deg']:.3f} [{ci3[0]:+.3f}, {ci3[1]:+.3f}] | "
            f"{c['reference_ideal_final_within_0.05_deg']['worst_deg']:.3f} / "
            f"{c['reference_rover_final_within_0.05_deg']['worst_deg']:.3f} | "
            f"{'yes' if e['holds'] else 'no'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the study, print its table and write its JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=12, help="rough tuning seeds (default 12)")
    p.add_argument("--workers", type=int)
    p.add_argument("--variant", action="append", choices=list(VARIANTS), help="only these (and the shipped)")
    p.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    p.add_argument("--judge", metavar="JSON", help="check a study's JSON again instead of running it")
    args = p.parse_args(argv)
    if args.judge:
        out = judge(json.loads(Path(args.judge).read_text(encoding="utf-8")))
    else:
        out = measure(args.seeds, args.workers, args.variant)
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(format_table(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
