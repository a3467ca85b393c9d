"""The seed-spread report of ``agents/evaluate_agents.py``: the suite's rule, over training seeds."""

from __future__ import annotations

import numpy as np
import pytest
from rliable import metrics

from agents import evaluate_agents as ev
from zoe_env.leaderboard.scoring import mean_over_strata

pytestmark = pytest.mark.core

# two strata of unequal size: the rule weighs strata, not episodes
LABELS = ["ramp"] * 2 + ["rough"] * 4


def test_a_seed_scores_by_the_suites_rule_with_strata_weighed_equally() -> None:
    scores = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    assert mean_over_strata(scores, LABELS) == pytest.approx(50.0)  # not 100 x 2/6
    out = ev.seed_spread({"s1": scores}, LABELS, resamples=50)
    assert out["per_seed"]["s1"] == pytest.approx(50.0)


def test_spread_mean_and_iqm_over_seeds() -> None:
    rng = np.random.default_rng(3)
    per_seed = {f"s{i}": rng.uniform(0, 1, len(LABELS)) for i in range(3)}
    out = ev.seed_spread(per_seed, LABELS, resamples=400)
    lab = np.asarray(LABELS)
    by_hand = {k: 100 * np.mean([v[lab == st].mean() for st in set(LABELS)]) for k, v in per_seed.items()}
    assert out["per_seed"] == pytest.approx(by_hand)
    assert out["mean"] == pytest.approx(np.mean(list(by_hand.values())))
    assert out["spread"] == pytest.approx([min(by_hand.values()), max(by_hand.values())])
    assert out["iqm"] == pytest.approx(100 * metrics.aggregate_iqm(np.stack(list(per_seed.values()))))
    lo, hi = out["ci95"]
    assert lo < out["score"] < hi


def test_the_bootstrap_resamples_seeds_as_well_as_episodes() -> None:
    # every seed's episodes are equal within the seed: only resampling seeds makes the CI wide
    per_seed = {"good": np.ones(len(LABELS)), "bad": np.zeros(len(LABELS))}
    out = ev.seed_spread(per_seed, LABELS, resamples=400)
    assert out["score"] == pytest.approx(50.0)
    assert out["ci95"][0] == pytest.approx(0.0)
    assert out["ci95"][1] == pytest.approx(100.0)
    one = ev.seed_spread({"good": np.ones(len(LABELS))}, LABELS, resamples=50)
    assert one["ci95"] == pytest.approx([100.0, 100.0])


def test_the_pass_rule_needs_the_pooled_gain_above_zero_and_no_stratum_wholly_below() -> None:
    rng = np.random.default_rng(3)
    labels = ["a"] * 12 + ["b"] * 12
    base = rng.uniform(0.3, 0.7, 24)
    noise = {f"s{k}": rng.normal(0.0, 0.01, 24) for k in range(3)}
    better = {k: base + 0.05 + n for k, n in noise.items()}
    verdict = ev.pass_rule(better, base, labels)
    assert verdict["passes"], verdict
    assert verdict["mean"] == pytest.approx(5.0, abs=1.0)
    assert set(verdict["strata"]) == {"a", "b"} and verdict["seeds"] == 3 and verdict["episodes"] == 24
    # a larger gain on one stratum does not buy a loss on the other
    lopsided = {k: base + np.where(np.arange(24) < 12, 0.20, -0.05) + n for k, n in noise.items()}
    verdict = ev.pass_rule(lopsided, base, labels)
    assert verdict["ci95"][0] > 0 and not verdict["passes"]
    assert "wholly below the base on b" in verdict["why"]
    # the base itself ties: a CI that holds 0 does not pass
    same = {k: base + n for k, n in noise.items()}
    verdict = ev.pass_rule(same, base, labels)
    assert not verdict["passes"] and "not above 0" in verdict["why"]


def test_groups_and_ablations_are_parsed_or_refused_by_name() -> None:
    assert ev._groups(["ff=runs/a,runs/b"]) == {"ff": [ev.Path("runs/a"), ev.Path("runs/b")]}
    with pytest.raises(SystemExit, match="NAME=RUN"):
        ev._groups(["runs/a"])
    with pytest.raises(SystemExit):
        ev.main(["--per-stratum", "1"])  # neither a group nor an ablation


def test_the_ablation_table_pairs_each_run_with_its_reference() -> None:
    out = {
        "suite": "heading-v1+x",
        "per_stratum": 3,
        "groups": {},
        "ablations": {
            "ff_s1": {
                "track": "feedforward",
                "base": "kinematic_3d",
                "base_score": 63.4,
                "ref_score": 23.4,
                "runs": {
                    "ff_add_s1": {
                        "score": 30.0,
                        "vs_ref": {"diff": 6.6, "ci95": [1.0, 12.0]},
                        "vs_base": {"diff": -33.4, "ci95": [-40.0, -27.0]},
                    }
                },
            }
        },
    }
    text = ev._markdown(out)
    assert "| ff_add_s1 | 30.0 | +6.6 [+1.0, +12.0] | -33.4 [-40.0, -27.0] |" in text
    assert "| ff_s1 (the reference) | 23.4 |" in text


def test_a_parts_effect_is_the_mean_over_seeds_of_each_pairs_difference() -> None:
    rng = np.random.default_rng(5)
    pairs = {f"s{i}": (rng.uniform(0, 1, len(LABELS)), rng.uniform(0, 1, len(LABELS))) for i in range(3)}
    out = ev.part_effect(pairs, LABELS, resamples=400)
    by_hand = {
        k: float(mean_over_strata(run, LABELS) - mean_over_strata(ref, LABELS))
        for k, (ref, run) in pairs.items()
    }
    assert out["per_seed"] == pytest.approx(by_hand)
    assert out["mean"] == pytest.approx(np.mean(list(by_hand.values())))
    assert out["ci95"][0] < out["mean"] < out["ci95"][1]


def test_a_parts_bootstrap_keeps_each_run_paired_with_its_reference() -> None:
    # the run is its reference plus 0.1 on every episode: a paired resample sees +10 every time,
    # where resampling the run's episodes apart from its reference's would not
    rng = np.random.default_rng(6)
    pairs = {}
    for i in range(3):
        ref = rng.uniform(0, 0.9, len(LABELS))
        pairs[f"s{i}"] = (ref, ref + 0.1)
    out = ev.part_effect(pairs, LABELS, resamples=400)
    assert out["mean"] == pytest.approx(10.0)
    assert out["ci95"] == pytest.approx([10.0, 10.0])


def test_a_parts_bootstrap_resamples_seeds() -> None:
    zeros, ones = np.zeros(len(LABELS)), np.ones(len(LABELS))
    # one seed says the part helps by 100 points, the other that it costs 100: no consistent sign
    out = ev.part_effect({"s1": (zeros, ones), "s2": (ones, zeros)}, LABELS, resamples=400)
    assert out["mean"] == pytest.approx(0.0)
    assert out["ci95"] == pytest.approx([-100.0, 100.0])


def test_parts_are_parsed_as_reference_run_pairs_or_refused_by_name() -> None:
    assert ev._parts(["cost=runs/a:runs/b,runs/c:runs/d"]) == {
        "cost": [(ev.Path("runs/a"), ev.Path("runs/b")), (ev.Path("runs/c"), ev.Path("runs/d"))]
    }
    with pytest.raises(SystemExit, match="REF:RUN"):
        ev._parts(["cost=runs/a,runs/b"])
    text = ev._markdown(
        {
            "suite": "heading-v1+x",
            "per_stratum": 3,
            "groups": {},
            "ablations": {},
            "parts": {
                "cost": {
                    "track": "feedforward",
                    "per_seed": {"a:b": 2.5, "c:d": -1.0},
                    "mean": 0.75,
                    "ci95": [-3.0, 4.0],
                }
            },
        }
    )
    assert "| cost | a:b +2.5, c:d -1.0 | +0.8 [-3.0, +4.0] |" in text


def test_the_reward_check_ranks_a_return_that_is_the_score_as_one_and_noise_lower() -> None:
    from agents import reward_vs_score as rv

    rng = np.random.default_rng(0)
    rows = []
    for _ in range(30):
        score = float(rng.uniform(0, 100))
        rows.append({"track": "feedforward", "policy": "base", "score": score, "return_score": score - 100.0,
                     "return_env": float(rng.normal()), "correction_costs": 0.0})  # fmt: skip
    (table,) = [r for r in rv.summarise(rows) if r["policy"] == "base"]
    assert table["rho_score"] == pytest.approx(1.0) and abs(table["rho_env"]) < 0.5
    assert "| feedforward | base | 30 | " in rv.markdown(rv.summarise(rows))


def test_the_sensing_headroom_reads_each_configurations_paired_difference_from_rover() -> None:
    from agents import sensing_headroom as sh

    rng = np.random.default_rng(1)
    shift = {name: 0.0 for name in sh.SENSING}
    shift.update({"rover, true dh": 10.0, "rover, exact encoders": -5.0, "ideal": 20.0})
    rows = []
    for stratum in ("ramp", "rough"):
        for seed in range(6):
            base = float(rng.uniform(20, 80))
            rows += [
                {"sensing": n, "stratum": stratum, "seed": seed, "score": base + d} for n, d in shift.items()
            ]
    table = {r["sensing"]: r for r in sh.summarise(rows)}
    assert "vs_rover" not in table["rover"]
    for name, diff in (("rover, true dh", 10.0), ("rover, exact encoders", -5.0), ("ideal", 20.0)):
        assert table[name]["vs_rover"]["diff"] == pytest.approx(diff)
        low, high = table[name]["vs_rover"]["ci"]
        assert low == pytest.approx(diff) and high == pytest.approx(diff)  # the same shift on every episode


def test_the_readme_block_is_replaced_whole_and_a_file_without_one_is_refused(tmp_path):
    page = tmp_path / "README.md"
    page.write_text(f"# Agents\n\n{ev.README_BEGIN}\nold table\n{ev.README_END}\n\nafter\n")
    ev.write_block(page, "| new | table |")
    assert ev.readme_block(page) == "| new | table |"
    assert page.read_text().startswith("# Agents\n\n") and page.read_text().endswith(
        f"{ev.README_END}\n\nafter\n"
    )
    bare = tmp_path / "bare.md"
    bare.write_text("no block\n")
    with pytest.raises(SystemExit, match="no generated block"):
        ev.write_block(bare, "x")


def test_the_agents_readme_block_is_the_committed_reports_markdown():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "agents"
    report = json.loads((root / "v2h-report.json").read_text(encoding="utf-8"))
    assert ev.readme_block(root / "README.md") == ev._markdown(report).strip("\n")
    assert (root / "v2h-report.md").read_text(encoding="utf-8") == ev._markdown(report) + "\n"
