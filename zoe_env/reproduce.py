"""Reproduce the paper's experiments (CONTROLLER.md §9) in the simulator, under both sensing profiles.

``zoe reproduce [--json PATH] [--plots DIR] [--seeds N] [--workers N]`` or
``python -m zoe_env.reproduce``. Each scenario is driven by the 2-D controller (roll
compensation off) and the 3-D controller (θ̃comp and s_comp on), plus, on the ramps and
rough terrain, the ablations that show what each ingredient contributes.

* The paper's simulation, under ``ideal`` sensing: the final heading error is the true yaw
  against the commanded path once the rover is back on flat ground (A19).
* The paper's field experiment (section VI), under ``rover`` sensing (Δh_robot inferred from
  roll, the encoders' calibration offsets, the gyro's drift): measured as the paper did, the
  final yaw against a reference run of the same path, seed and sensing draws with the obstacle
  removed (Fig. 12's caption), by the rover's own yaw estimate, the true yaw beside it.

:func:`comparison` puts both beside the paper's simulation and the real Zoë, and names for each
gap over 0.2° the model difference held responsible, with the run that removes it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zoe_env import interface, rollout, terrain
from zoe_env.config import resolve
from zoe_env.controllers import Kinematic2D, Kinematic3D
from zoe_env.env import ZoeEnv

__all__ = ["CONTROLLERS", "SCENARIOS", "Scenario", "main", "run_all"]

SUITE = "paper-v1"
STEER, AXLE_ROLL = interface.field_slice("steer"), interface.field_slice("axle_roll")

# name -> (description, constructor kwargs); "3d" is the benchmark's default 3-D controller.
CONTROLLERS: dict[str, tuple[str, dict[str, Any]]] = {
    "2d": ("2-D law, eq. (1)", {}),
    "3d": ("3-D law, θ̃comp + s_comp, 0.5 m/s² acceleration limit", {}),
    "3d_as_written": (
        "3-D, Algorithm 2 as written: no acceleration limit, no smoothing",
        {"accel_limit": None},
    ),
    "3d_theta_only": ("3-D, θ̃comp alone (s_comp = 1)", {"use_s_comp": False}),
    "3d_s_only": ("3-D, s_comp alone (θ̃comp = ±θ̃)", {"use_theta_comp": False}),
    "3d_roll_dh": ("3-D, Δh_robot inferred from roll (the paper's hardware)", {"dh_source": "roll"}),
}
ABLATIONS = ("2d", "3d", "3d_as_written", "3d_theta_only", "3d_s_only", "3d_roll_dh")


@dataclass(frozen=True)
class Scenario:
    """One experiment: env kwargs, seeds, the controllers that drive it, how it is sensed and measured.

    ``reference`` measures each episode against its reference run (the paper's field method);
    ``model`` names an entry of :data:`MODEL_EDITS` applied to the model.
    """

    description: str
    env_kwargs: dict[str, Any]
    seeds: tuple[int, ...] = (0,)
    controllers: tuple[str, ...] = ("2d", "3d")
    random_terrain: bool = False
    sensing: Any = "ideal"
    reference: bool = False
    model: str | None = None


def _roll_asymmetry(spec: Any) -> None:
    """Make the rear axle roll 0.7 times as far as the front (the linkage φ_rear = -0.7 φ_front).

    The paper's real Zoë rolled more at its front axle than at its rear; the ratio is assumed.
    """
    for eq in spec.equalities:
        if eq.name == "roll_linkage":
            eq.data[:5] = [0.0, -REAR_ROLL_RATIO, 0.0, 0.0, 0.0]


REAR_ROLL_RATIO = 0.7  # assumed: no source gives the real rover's ratio
MODEL_EDITS = {"roll_asymmetry": _roll_asymmetry}
FIELD_SEEDS = tuple(range(6))  # the ramp is fixed: the seeds vary the sensing draws
NO_OFFSETS = {"profile": "rover", "steer_offset": 0.0, "roll_offset": 0.0}

RAMP_WIDE = terrain.RampConfig(side="left", width=10.0)  # room for the arc's sideways drift
ROUGH_WIDE = terrain.RoughConfig(width=24.0)  # a 30 m arc drifts 9 m sideways over 24 m
RAMP, RAMP_RIGHT = {"preset": "ramp"}, {"preset": "ramp", "terrain": "ramp_right"}
SCENARIOS: dict[str, Scenario] = {
    "flat": Scenario("flat ground, 0.5 m/s, straight", {"preset": "flat"}),
    "ramp_left": Scenario(
        "ramp (1.71 m x 0.41 m, 36°) under the left wheels, 0.15 m/s, straight", RAMP, controllers=ABLATIONS
    ),
    "ramp_right": Scenario("the same ramp under the right wheels", RAMP_RIGHT, controllers=ABLATIONS),
    "rough": Scenario(
        "random rough terrain, RMS 0.15 m, correlation 0.75 m, 0.5 m/s, straight",
        {"preset": "rough"},
        seeds=tuple(range(10)),
        controllers=ABLATIONS,
        random_terrain=True,
    ),
    "ramp_left_arc": Scenario(
        "left ramp driven on a left arc, R = 20 m",
        {"preset": "ramp", "terrain": RAMP_WIDE, "command": {"turn_radius": 20.0}},
    ),
    "rough_arc": Scenario(
        "rough terrain driven on a left arc, R = 30 m",
        {
            "preset": "rough",
            "terrain": ROUGH_WIDE,
            "command": {"turn_radius": 30.0},
            "episode": {"length": 24.0},
        },
        seeds=tuple(range(10)),
        random_terrain=True,
    ),
    # the paper's field experiment: rover sensing, against the reference run
    "field_ramp_left": Scenario(
        "field: the left ramp, rover sensing, against the reference run", RAMP, FIELD_SEEDS, sensing="rover",
        reference=True,
    ),
    "field_ramp_right": Scenario(
        "field: the right ramp, rover sensing, against the reference run", RAMP_RIGHT, FIELD_SEEDS,
        sensing="rover", reference=True,
    ),
    "field_rough": Scenario(
        "field: rough terrain, rover sensing, against the reference run", {"preset": "rough"},
        tuple(range(10)), random_terrain=True, sensing="rover", reference=True,
    ),
    # the model differences held responsible for the gaps to the real rover (comparison())
    "field_ramp_left_no_offsets": Scenario(
        "field, left ramp, without the encoders' calibration offsets", RAMP, FIELD_SEEDS[:3],
        sensing=NO_OFFSETS, reference=True,
    ),
    "field_ramp_left_roll_asymmetry": Scenario(
        "field, left ramp, the rear axle rolling 0.7 times the front", RAMP, FIELD_SEEDS[:3], sensing="rover",
        reference=True, model="roll_asymmetry",
    ),
    "field_ramp_right_roll_asymmetry": Scenario(
        "field, right ramp, the rear axle rolling 0.7 times the front", RAMP_RIGHT, FIELD_SEEDS[:3],
        sensing="rover", reference=True, model="roll_asymmetry",
    ),
}  # fmt: skip


@dataclass
class Episode:
    """One traced episode: its final heading error and per-step traces for the figures.

    In a ``reference`` scenario the final heading error is the true yaw's difference from the
    reference run's at the end, and ``estimated_final_deg`` the rover's own estimate of it.
    """

    scenario: str
    controller: str
    seed: int
    final_heading_error_deg: float
    traces: dict[str, np.ndarray] = field(repr=False)
    failure: str | None = None
    estimated_final_deg: float | None = None


def _make_controller(name: str, env: ZoeEnv) -> Kinematic2D | Kinematic3D:
    kwargs = CONTROLLERS[name][1]
    controller: Kinematic2D | Kinematic3D = (
        Kinematic2D.for_env(env) if name == "2d" else Kinematic3D.for_env(env, **kwargs)
    )
    return controller


def _env(spec: Scenario) -> ZoeEnv:
    edit = MODEL_EDITS[spec.model] if spec.model is not None else None
    # info_truth: yaw, slip, wheel centres and the estimates' truth for the figures and the field measure
    return ZoeEnv(**spec.env_kwargs, sensing=spec.sensing, info_truth=True, model_edit=edit)


def _estimated_yaw(info: dict[str, Any]) -> float:
    estimate = info["estimate"]
    return float(estimate["yaw"] + estimate["error"]["yaw"])


def run_episode(scenario: str, controller: str, seed: int) -> Episode:
    """Drive one traced episode of ``scenario`` with ``controller`` from ``seed`` (and its reference)."""
    spec = SCENARIOS[scenario]
    env = _env(spec)
    policy = _make_controller(controller, env)
    rows: dict[str, list[Any]] = {
        k: []
        for k in (
            "time",
            "yaw",
            "estimated_yaw",
            "heading_error",
            "cross_track",
            "steer",
            "axle_roll",
            "wheel_speed_cmd",
            "s_comp",
            "slope",
            "slip",
            "slip_valid",
            "wheel_centres",
        )
    }
    steer, axle_roll = (
        interface.field_slice("steer", env.track),
        interface.field_slice("axle_roll", env.track),
    )

    def trace(info: dict[str, Any], obs: Any, action: Any) -> None:
        if info["failure"] == "physics_error":
            return
        fields_ = {
            "time": info["time"],
            "yaw": info["yaw"],
            "estimated_yaw": _estimated_yaw(info),
            "heading_error": info["heading_error"],
            "cross_track": info["cross_track_error"],
            "steer": obs[steer].copy(),
            "axle_roll": float(obs[axle_roll][0]),
            "wheel_speed_cmd": np.asarray(action, dtype=np.float64) * env.sim.geometry.wheel_speed_limit,
            "slip": info["wheel_slip"],
            "slip_valid": info["slip_valid"],
            "wheel_centres": info["wheel_centres"],
        }
        if isinstance(policy, Kinematic3D):
            diag = policy.diagnostics()
            fields_["s_comp"], fields_["slope"] = diag["s_comp"], diag["slopes"]
        else:
            fields_["s_comp"], fields_["slope"] = np.ones(4), np.zeros(4)
        for key, value in fields_.items():
            rows[key].append(value)

    summary = rollout.run_episode(env, policy, seed, on_step=trace)
    traces = {k: np.asarray(v) for k, v in rows.items()}
    final = summary.final_heading_error_deg
    estimated = None
    if spec.reference:
        last: list[dict[str, Any]] = [{}]

        def keep(info: dict[str, Any], obs: Any, action: Any) -> None:
            last[0] = info

        ref = rollout.run_episode(env, policy, seed, reference=True, on_step=keep)
        final -= ref.final_heading_error_deg
        estimated = math.degrees(float(traces["estimated_yaw"][-1]) - _estimated_yaw(last[0]))
        if ref.failure is not None and summary.failure is None:
            summary = ref
    env.close()
    return Episode(scenario, controller, seed, final, traces, summary.failure, estimated)


def _ci95(values: Sequence[float]) -> float:
    """Return the half-width of the 95 % confidence interval of the mean (Student t)."""
    n = len(values)
    if n < 2:
        return 0.0
    from scipy import stats

    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))


def _slope_phases(ep: Episode, wheel: int) -> dict[str, float]:
    """Compare Algorithm 2's slope estimate with the wheel centre's true path slope (deg).

    Climbing and descending phases are where the centre's true path slope exceeds ±15°;
    each figure is a median over its phase, slip (eq. 12) included.
    """
    t = ep.traces
    centre = t["wheel_centres"][:, wheel, :]
    step = np.diff(centre, axis=0, prepend=centre[:1])
    run = np.linalg.norm(step[:, :2], axis=1)
    true = np.degrees(np.arctan2(step[:, 2], np.maximum(run, 1e-9)))
    estimate = np.degrees(t["slope"][:, wheel])
    out: dict[str, float] = {}
    for phase, mask in (("climb", true > 15.0), ("descent", true < -15.0)):
        if np.count_nonzero(mask) < 3:
            continue
        slip = t["slip"][:, wheel][mask & t["slip_valid"][:, wheel]]
        out[f"{phase}_true_path_slope_deg"] = float(np.median(np.abs(true[mask])))
        out[f"{phase}_estimated_slope_deg"] = float(np.median(np.abs(estimate[mask])))
        out[f"{phase}_slip_pct"] = float(np.median(slip)) if slip.size else math.nan
    return out


def summarise(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Return the JSON document: per scenario and controller, the metrics over seeds."""
    doc: dict[str, Any] = {"suite": SUITE, "scenarios": {}}
    for name, spec in SCENARIOS.items():
        block: dict[str, Any] = {}
        for ctrl in spec.controllers:
            eps = sorted(
                (e for e in episodes if e.scenario == name and e.controller == ctrl), key=lambda e: e.seed
            )
            if not eps:
                continue
            finals = [e.final_heading_error_deg for e in eps]
            valid = [e.traces["slip"][e.traces["slip_valid"]] for e in eps]
            slip = np.concatenate(valid) if valid else np.zeros(0)
            entry: dict[str, Any] = {
                "final_heading_error_deg": {
                    "mean": float(np.mean(finals)),
                    "ci95": _ci95(finals),
                    "per_seed": finals,
                },
                "mean_abs_final_heading_error_deg": float(np.mean(np.abs(finals))),
                "max_abs_heading_error_deg": float(
                    max(np.degrees(np.max(np.abs(e.traces["heading_error"]))) for e in eps)
                ),
                "max_abs_cross_track_m": float(max(np.max(np.abs(e.traces["cross_track"])) for e in eps)),
                "peak_s_comp": float(max(np.max(e.traces["s_comp"]) for e in eps)),
                "mean_abs_slip_pct": float(np.mean(np.abs(slip))) if slip.size else 0.0,
                "seeds": [e.seed for e in eps],
                "failures": [e.failure for e in eps if e.failure],
            }
            if spec.reference:
                estimated = [float(e.estimated_final_deg) for e in eps if e.estimated_final_deg is not None]
                entry["estimated_final_deg"] = {"mean": float(np.mean(estimated)), "per_seed": estimated}
                entry["mean_abs_estimated_final_deg"] = float(np.mean(np.abs(estimated)))
            if name.startswith("ramp") and ctrl != "2d":
                front = 0 if "left" in name else 1  # the wheels that cross the ramp
                entry["front_wheel_on_ramp"] = _slope_phases(eps[0], front)
                entry["rear_wheel_on_ramp"] = _slope_phases(eps[0], front + 2)
            block[ctrl] = entry
        if "2d" in block and "3d" in block and len(block["2d"]["seeds"]) > 1:
            worse = [
                s
                for s, a, b in zip(
                    block["2d"]["seeds"],
                    block["2d"]["final_heading_error_deg"]["per_seed"],
                    block["3d"]["final_heading_error_deg"]["per_seed"],
                    strict=True,
                )
                if abs(b) > abs(a)
            ]
            block["3d"]["worse_than_2d_seeds"] = worse
        doc["scenarios"][name] = block
    return doc


# |final heading error| (deg): the paper's simulation and the real Zoë (CONTROLLER.md §9). The
# paper simulated the left ramp only; its "eliminated" is 0. The rough -4.4 deg was one terrain.
PAPER: dict[tuple[str, str], tuple[float | None, float | None]] = {
    ("ramp_left", "2d"): (2.4, 2.1),
    ("ramp_left", "3d"): (0.0, 0.3),
    ("ramp_right", "2d"): (2.4, 3.3),
    ("ramp_right", "3d"): (0.0, 0.3),
    ("rough", "2d"): (4.4, None),
    ("rough", "3d"): (0.0, None),
}
# The model difference held responsible for a gap to the real rover, and the runs that remove it.
GAPS: dict[str, tuple[str, tuple[str, ...]]] = {
    "2d": (
        "the real rover's left/right asymmetry (2.1 deg left against 3.3 right): the model is "
        "mirror-symmetric, and neither the encoders' calibration offsets nor a front/rear roll "
        "asymmetry moves its sides apart",
        ("field_ramp_left_no_offsets", "field_ramp_left_roll_asymmetry", "field_ramp_right_roll_asymmetry"),
    ),
    "3d": (
        "the real rover's front axle rolled more than its rear (the paper's hardware asymmetry); the "
        "model's linkage holds the rear at exactly -1 x the front",
        ("field_ramp_left_roll_asymmetry", "field_ramp_right_roll_asymmetry"),
    ),
}
GAP_LIMIT_DEG = 0.2


def comparison(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Return one row per experiment and controller: the simulation under both profiles, the paper, Zoë.

    A row whose rover-sensing figure is more than 0.2° from the real Zoë's names the model
    difference held responsible and the figures of the runs that remove it.
    """
    sc = doc["scenarios"]
    rows = []
    for (name, ctrl), (paper_sim, real) in PAPER.items():
        ideal = sc.get(name, {}).get(ctrl)
        field_ = sc.get(f"field_{name}", {}).get(ctrl)
        if ideal is None and field_ is None:
            continue
        row: dict[str, Any] = {
            "experiment": name,
            "controller": ctrl,
            "sim_ideal_deg": None if ideal is None else ideal["mean_abs_final_heading_error_deg"],
            "sim_rover_estimate_deg": None if field_ is None else field_["mean_abs_estimated_final_deg"],
            "sim_rover_true_deg": None if field_ is None else field_["mean_abs_final_heading_error_deg"],
            "paper_sim_deg": paper_sim,
            "real_zoe_deg": real,
        }
        if real is not None and field_ is not None:
            gap = field_["mean_abs_estimated_final_deg"] - real
            row["gap_deg"] = gap
            if abs(gap) > GAP_LIMIT_DEG:
                why, runs = GAPS[ctrl]
                row["held_responsible"] = why
                row["runs"] = {
                    run: sc[run][ctrl]["mean_abs_estimated_final_deg"]
                    for run in runs
                    if ctrl in sc.get(run, {})
                }
        rows.append(row)
    return rows


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """Return the comparison as a text table, the gaps' explanations under it."""

    def cell(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [
        "|final heading error| (deg): simulation under ideal, under rover (the rover's estimate | the true "
        "yaw, against the reference run), the paper's simulation, the real Zoe",
        f"{'experiment':<12} {'ctrl':<4} {'ideal':>6} {'rover est':>9} {'true':>6} {'paper':>6} {'Zoe':>6}",
    ]
    notes = []
    for r in rows:
        lines.append(
            f"{r['experiment']:<12} {r['controller']:<4} {cell(r['sim_ideal_deg']):>6} "
            f"{cell(r['sim_rover_estimate_deg']):>9} {cell(r['sim_rover_true_deg']):>6} "
            f"{cell(r['paper_sim_deg']):>6} {cell(r['real_zoe_deg']):>6}"
        )
        if "held_responsible" in r:
            runs = ", ".join(f"{k} {v:.2f}" for k, v in r["runs"].items())
            notes.append(
                f"  {r['experiment']} {r['controller']}: gap {r['gap_deg']:+.2f} deg; held responsible: "
                f"{r['held_responsible']}; runs: {runs}"
            )
    return "\n".join(lines + notes)


def checks(doc: dict[str, Any]) -> list[tuple[str, bool, str]]:
    """Return the paper's results that must hold, as (claim, holds, measured)."""
    sc = doc["scenarios"]
    out: list[tuple[str, bool, str]] = []

    def mean_abs(scenario: str, ctrl: str) -> float:
        return float(sc[scenario][ctrl]["mean_abs_final_heading_error_deg"])

    def mean(scenario: str, ctrl: str) -> float:
        return float(sc[scenario][ctrl]["final_heading_error_deg"]["mean"])

    def ran(*names: str) -> bool:
        return all(sc.get(n, {}).get(c) for n in names for c in ("2d", "3d"))

    if ran("flat"):
        worst = max(mean_abs("flat", c) for c in ("2d", "3d"))
        out.append(("flat: both controllers |final error| < 0.2 deg", worst < 0.2, f"{worst:.3f} deg"))
    if ran("ramp_left", "ramp_right"):
        left, right = mean("ramp_left", "2d"), mean("ramp_right", "2d")
        out.append(
            (
                "ramp: 2-D |final error| in [1, 5] deg",
                1 <= abs(left) <= 5 and 1 <= abs(right) <= 5,
                f"left {left:+.2f}, right {right:+.2f} deg",
            )
        )
        out.append(
            (
                "ramp: left and right mirrored within 0.2 deg",
                left * right < 0 and abs(left + right) < 0.2,
                f"sum {left + right:+.3f} deg",
            )
        )
        for side in ("ramp_left", "ramp_right"):
            cut = 1 - mean_abs(side, "3d") / mean_abs(side, "2d")
            out.append((f"{side}: 3-D cuts |error| by >= 80 %", cut >= 0.8, f"{100 * cut:.0f} %"))
    if ran("rough"):
        cut = 1 - mean_abs("rough", "3d") / mean_abs("rough", "2d")
        n = len(sc["rough"]["3d"]["seeds"])
        out.append((f"rough ({n} seeds): 3-D cuts mean |error| by >= 70 %", cut >= 0.7, f"{100 * cut:.0f} %"))
    return out


def _tasks(
    seeds: int | None, scenarios: Sequence[str] | None, controllers: Sequence[str] | None
) -> list[tuple[str, str, int]]:
    tasks = []
    for name, spec in SCENARIOS.items():
        if scenarios is not None and name not in scenarios:
            continue
        chosen = spec.seeds if seeds is None or not spec.random_terrain else tuple(range(seeds))
        for ctrl in spec.controllers:
            if controllers is None or ctrl in controllers:
                tasks += [(name, ctrl, s) for s in chosen]
    return tasks


def _expected_time(spec: Scenario) -> float:
    """Return the simulated seconds a scenario's episode lasts (twice with a reference run)."""
    cfg = resolve(**spec.env_kwargs)
    return (2.0 if spec.reference else 1.0) * cfg.episode.length / max(abs(cfg.command.speed), 0.05)


def _run_task(task: tuple[str, str, int]) -> Episode:
    return run_episode(*task)


def run_all(
    seeds: int | None = None,
    workers: int | None = None,
    scenarios: Sequence[str] | None = None,
    controllers: Sequence[str] | None = None,
) -> list[Episode]:
    """Run every (scenario, controller, seed) over ``workers`` processes (default: all cores).

    ``scenarios`` and ``controllers`` restrict the run to those names.
    """
    for name in scenarios or ():
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    for name in controllers or ():
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    tasks = _tasks(seeds, scenarios, controllers)
    # the longest episodes first, so that the pool's last tasks are short
    tasks.sort(key=lambda t: -_expected_time(SCENARIOS[t[0]]))
    n = workers or os.cpu_count() or 1
    if n == 1:
        return [_run_task(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=n) as pool:
        return list(pool.map(_run_task, tasks))


def format_table(doc: dict[str, Any]) -> str:
    """Return the stdout table of the reproduction."""
    wide = max([14, *(len(name) for name in doc["scenarios"])])
    lines = [
        f"{'scenario':<{wide}} {'controller':<14} {'final heading error (deg)':>27} {'max|err|':>9} "
        f"{'max|xte| m':>10} {'peak s':>7} {'|slip| %':>8}"
    ]
    for name, block in doc["scenarios"].items():
        for ctrl, e in block.items():
            f = e["final_heading_error_deg"]
            n = len(f["per_seed"])
            final = f"{f['mean']:+7.2f} ± {f['ci95']:4.2f} (n={n:2d})"
            lines.append(
                f"{name:<{wide}} {ctrl:<14} {final:>27} {e['max_abs_heading_error_deg']:9.2f} "
                f"{e['max_abs_cross_track_m']:10.3f} {e['peak_s_comp']:7.3f} {e['mean_abs_slip_pct']:8.2f}"
            )
    return "\n".join(lines)


def plot(episodes: Sequence[Episode], directory: str) -> list[str]:
    """Write the paper's figures (8, 9, 11, 15) as PNGs into ``directory``; return their paths."""
    from zoe_env._plotting import pyplot, save

    plt = pyplot()

    os.makedirs(directory, exist_ok=True)
    by_key = {(e.scenario, e.controller, e.seed): e for e in episodes}
    written = []

    def pose_figure(scenario: str, seed: int, filename: str, title: str) -> None:
        if not any((scenario, c, seed) in by_key for c in ("2d", "3d")):
            return
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        for ctrl, style in (("2d", "--"), ("3d", "-")):
            ep = by_key.get((scenario, ctrl, seed))
            if ep is None:
                continue
            t = ep.traces
            axes[0].plot(t["time"], np.degrees(t["yaw"]), style, label=f"{ctrl} yaw")
            axes[1].plot(t["time"], np.degrees(t["steer"][:, 0]), style, label=f"{ctrl} front")
            axes[1].plot(t["time"], np.degrees(t["steer"][:, 1]), style, label=f"{ctrl} rear")
            axes[2].plot(t["time"], np.degrees(t["axle_roll"]), style, label=f"{ctrl} front roll")
        for ax, ylabel in zip(axes, ("yaw (deg)", "steer angle (deg)", "axle roll (deg)"), strict=True):
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(title)
        written.append(save(fig, os.path.join(directory, filename), dpi=110))

    pose_figure("ramp_left", 0, "fig8_ramp_left.png", "Fig. 8: left wheels over the ramp, 0.15 m/s")
    pose_figure("rough", 0, "fig11_rough.png", "Fig. 11: rough terrain (seed 0), 0.5 m/s")

    ep = by_key.get(("ramp_left", "3d", 0))
    if ep is not None:
        t = ep.traces
        fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for wheel, name in ((0, "FL"), (2, "RL")):
            axes[0].plot(t["time"], np.degrees(t["slope"][:, wheel]), label=f"{name} slope estimate")
            axes[1].plot(t["time"], t["s_comp"][:, wheel], label=f"{name} s_comp")
        axes[0].axhline(36, color="k", lw=0.6, ls=":", label="ramp face 36°")
        axes[0].axhline(-36, color="k", lw=0.6, ls=":")
        axes[0].set_ylabel("slope (deg)")
        axes[1].set_ylabel("s_comp")
        axes[1].set_xlabel("time (s)")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle("Fig. 9: Algorithm 2 on the left ramp (3-D controller)")
        written.append(save(fig, os.path.join(directory, "fig9_ramp_left_scomp.png"), dpi=110))

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, sharey=True)
    for ax, ctrl in zip(axes, ("2d", "3d"), strict=True):
        ep = by_key.get(("ramp_left", ctrl, 0))
        if ep is None:
            continue
        for wheel, name in enumerate(("FL", "FR", "RL", "RR")):
            ax.plot(ep.traces["time"], ep.traces["wheel_speed_cmd"][:, wheel], label=name)
        ax.set_ylabel(f"{ctrl} wheel speed (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 15: commanded wheel speeds on the left ramp")
    written.append(save(fig, os.path.join(directory, "fig15_ramp_left_wheels.png"), dpi=110))
    return written


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``zoe reproduce``."""
    parser = argparse.ArgumentParser(prog="zoe reproduce", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return parser


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the reproduction's options to ``parser``."""
    parser.add_argument("--json", metavar="PATH", help="write the results as JSON")
    parser.add_argument("--plots", metavar="DIR", help="write the paper's figures as PNGs")
    parser.add_argument(
        "--num-seeds", type=int, metavar="N", help="terrain seeds for the random scenarios (default 10)"
    )
    # --seeds is a seed range in every other command: refused here with the new name
    parser.add_argument("--seeds", dest="old_seeds", help=argparse.SUPPRESS)
    parser.add_argument("--workers", type=int, help="processes (default: all cores)")
    parser.add_argument(
        "--scenarios", nargs="+", metavar="NAME", help=f"run only these (of {', '.join(SCENARIOS)})"
    )


def main(args: argparse.Namespace | None = None) -> int:
    """Run the reproduction, print its table and checks; return 0 when every check holds."""
    if args is None:
        args = build_parser().parse_args()
    if getattr(args, "old_seeds", None) is not None:
        raise SystemExit(
            "zoe reproduce: the number of terrain seeds is --num-seeds N (--seeds is a range elsewhere)"
        )
    if args.plots:  # before the episodes, not after them
        from zoe_env._extras import require

        require("viz", "--plots", "matplotlib")
    try:
        episodes = run_all(args.num_seeds, args.workers, getattr(args, "scenarios", None))
    except ValueError as err:
        raise SystemExit(f"zoe reproduce: {err}") from None
    doc = summarise(episodes)
    print(f"Reproduction of Seegmiller & Wettergreen (IROS 2011), suite {SUITE}")
    print(format_table(doc))
    results = checks(doc)
    doc["checks"] = [{"claim": c, "holds": ok, "measured": m} for c, ok, m in results]
    print()
    for claim, ok, measured in results:
        print(f"  [{'ok' if ok else 'FAIL'}] {claim}: {measured}")
    doc["comparison"] = comparison(doc)
    print()
    print(format_comparison(doc["comparison"]))
    rough = doc["scenarios"].get("rough", {}).get("3d", {})
    if "worse_than_2d_seeds" in rough:
        print(f"  rough: seeds where 3-D ends worse than 2-D: {rough['worse_than_2d_seeds']}")
    for side in ("ramp_left", "ramp_right"):
        for wheel in ("front", "rear"):
            phases = doc["scenarios"].get(side, {}).get("3d", {}).get(f"{wheel}_wheel_on_ramp")
            if phases:
                text = ", ".join(
                    f"{k.replace('_deg', '').replace('_pct', ' %')} {v:.1f}" for k, v in phases.items()
                )
                print(f"  {side}, 3-D, {wheel} wheel on the 36 deg ramp: {text}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
    if args.plots:
        for path in plot(episodes, args.plots):
            print(f"  wrote {path}")
    return 0 if all(ok for _, ok, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
