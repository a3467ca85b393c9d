"""The paper's results reproduced in the simulator (2-D and 3-D controllers), under both sensing profiles."""

from __future__ import annotations

import json

import numpy as np
import pytest

from zoe_env import reproduce


@pytest.fixture(scope="module")
def doc():
    episodes = reproduce.run_all(
        seeds=10, workers=2, scenarios=["flat", "ramp_left", "ramp_right", "rough"], controllers=["2d", "3d"]
    )
    return reproduce.summarise(episodes)


def test_every_claimed_result_holds(doc):
    results = reproduce.checks(doc)
    assert len(results) == 6
    failed = [(claim, measured) for claim, ok, measured in results if not ok]
    assert failed == []


def test_ramp_numbers_against_the_paper(doc):
    left = doc["scenarios"]["ramp_left"]
    right = doc["scenarios"]["ramp_right"]
    assert 1.0 <= left["2d"]["final_heading_error_deg"]["mean"] <= 5.0  # paper: +2.4 deg
    assert -5.0 <= right["2d"]["final_heading_error_deg"]["mean"] <= -1.0
    # descending, the front wheel slides and Algorithm 2 reads the slope too steep (paper: 5-10 deg, -17 %)
    phases = left["3d"]["front_wheel_on_ramp"]
    assert phases["descent_slip_pct"] < -5.0
    assert 3.0 < phases["descent_estimated_slope_deg"] - phases["descent_true_path_slope_deg"] < 12.0
    # the rear wheel rolls without sliding and reads the climb right (paper: "about right")
    rear = left["3d"]["rear_wheel_on_ramp"]
    assert abs(rear["climb_estimated_slope_deg"] - rear["climb_true_path_slope_deg"]) < 3.0
    assert left["3d"]["peak_s_comp"] <= 1.5 + 1e-12


def test_rough_reports_the_distribution(doc):
    rough = doc["scenarios"]["rough"]
    per_seed = rough["2d"]["final_heading_error_deg"]["per_seed"]
    assert len(per_seed) == 10 and len(set(per_seed)) == 10  # ten distinct terrains
    assert rough["2d"]["final_heading_error_deg"]["ci95"] > 0
    two, three = rough["2d"], rough["3d"]
    assert two["seeds"] == three["seeds"] and len(two["seeds"]) == 10
    worse = [  # recomputed from the per-seed errors: the seeds where 3-D ends farther off than 2-D
        s
        for s, a, b in zip(
            two["seeds"],
            two["final_heading_error_deg"]["per_seed"],
            three["final_heading_error_deg"]["per_seed"],
            strict=True,
        )
        if abs(b) > abs(a)
    ]
    assert three["worse_than_2d_seeds"] == worse and len(worse) < 10  # 3-D is not worse everywhere


def test_json_schema(doc, tmp_path):
    path = tmp_path / "out.json"
    path.write_text(json.dumps(doc))
    loaded = json.loads(path.read_text())
    assert isinstance(loaded["suite"], str)
    entry = loaded["scenarios"]["ramp_left"]["3d"]["final_heading_error_deg"]
    assert set(entry) == {"mean", "ci95", "per_seed"}
    assert all(isinstance(v, float) for v in entry["per_seed"])


def test_plots_are_written(tmp_path):
    episodes = [reproduce.run_episode("ramp_left", c, 0) for c in ("2d", "3d")]
    paths = reproduce.plot(episodes, str(tmp_path))
    names = {p.split("/")[-1] for p in paths}
    assert {"fig8_ramp_left.png", "fig9_ramp_left_scomp.png", "fig15_ramp_left_wheels.png"} <= names
    for p in paths:
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="unknown scenario"):
        reproduce.run_all(scenarios=["moon"])
    with pytest.raises(ValueError, match="unknown controller"):
        reproduce.run_all(controllers=["psychic"])


def test_arc_scenarios_measure_against_the_tangent():
    ep = reproduce.run_episode("ramp_left_arc", "2d", 0)
    assert ep.failure is None
    # the rover turned about 25 degrees along a 20 m radius arc; the error stays small against it
    yaw_end = np.degrees(ep.traces["yaw"][-1])
    assert 20.0 < yaw_end < 30.0
    assert abs(ep.final_heading_error_deg) < 5.0


def test_the_field_experiment_measures_against_the_reference_run():
    """Under rover sensing the 2-D law's drift from its steer encoders' offsets is in both runs;
    against the reference run the ramp's own error remains, by the rover's estimate and in truth."""
    ep = reproduce.run_episode("field_ramp_left", "2d", 1)
    assert ep.failure is None and ep.estimated_final_deg is not None
    assert 2.0 < ep.final_heading_error_deg < 2.8  # the paper's 2.4 deg in simulation
    assert abs(ep.estimated_final_deg - ep.final_heading_error_deg) < 0.1  # the gyro drifts little


def test_the_comparison_names_what_explains_each_gap_over_a_fifth_of_a_degree():
    def block(value):
        return {"2d": {"mean_abs_final_heading_error_deg": value, "mean_abs_estimated_final_deg": value}}

    doc = {
        "scenarios": {
            "ramp_left": block(2.4),
            "field_ramp_left": block(2.25),  # 0.15 from the real 2.1: no explanation owed
            "ramp_right": block(2.4),
            "field_ramp_right": block(2.4),  # 0.9 from the real 3.3: explained, with its runs
            "field_ramp_left_no_offsets": block(2.41),
        }
    }
    rows = {(r["experiment"], r["controller"]): r for r in reproduce.comparison(doc)}
    assert "held_responsible" not in rows[("ramp_left", "2d")]
    right = rows[("ramp_right", "2d")]
    assert right["gap_deg"] == pytest.approx(2.4 - 3.3) and "asymmetry" in right["held_responsible"]
    assert right["runs"] == {"field_ramp_left_no_offsets": 2.41}
    text = reproduce.format_comparison(list(rows.values()))
    assert "held responsible" in text and "3.30" in text
