"""The suite's resolution per CPU-second: what each design of a suite buys, measured on tuning seeds.

``python benchmarks/suite_design.py [--db runs/audit-power.db] [--json benchmarks/suite_design.json]``
reads the default entries' episodes on heading-v1's strata rebuilt on the audit's tuning seeds
(``python benchmarks/audit_power.py collect`` stores them: 16 a stratum, every row with its wall
time and its heading error at 1 Hz) and prints, per track:

* each stratum's spread of the paired per-episode score difference (points, the median over the
  track's pairs of entries) and its cost (CPU-seconds of every entry's run and reference run of one
  episode: what one more episode of that stratum costs the main job);
* for each design (episodes a stratum), the minimum detectable difference (MDD, 80 % power, the
  leaderboard's test), its CPU-seconds, and the figure of merit MDD x sqrt(CPU-seconds), lower is
  better, which scaling every stratum's count leaves unchanged; and the CPU-seconds a design needs
  to reach an MDD of 4 and of 2 points;
* the CPU-seconds for both tracks to reach an MDD of 4 and of 2 points, with one set of counts
  for both against each track its own episodes (a track's episode then costs only its own
  entries' runs);
* for episodes cut short (the heading error at a share of each episode's time, from the 1 Hz
  trace; feedforward only, as the cross-track RMS of a cut episode is not stored), each pair's
  effect, its SE and the figure SE x sqrt(CPU-seconds) / |effect|: a cut episode's errors are
  smaller, so its MDD is too, but so is the difference it is asked to see.

The designs: heading-v1's counts; equal counts; Neyman's allocation for each track
(n_h proportional to sigma_h / sqrt(c_h), the optimum of a stratified mean of equal weights at a
fixed cost); and the joint optimum of both tracks (the least CPU-seconds at which both reach the
same MDD), solved numerically.

The spread of a design is analytic: SE^2 = (100 / H)^2 sum_h sigma_h^2 / n_h, the variance of the
mean over H strata of each stratum's mean paired difference; ``tests/test_benchmarks.py`` checks it
against the leaderboard's own stratified bootstrap (:func:`zoe_env.leaderboard.scoring.compare`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from zoe_env.leaderboard.scoring import Z_POWER_80

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DB = ROOT / "runs" / "audit-power.db"
TARGETS = (4.0, 2.0)  # the MDDs the resolution issue asks of the default and the full tier
CUT_SHARES = (0.25, 0.5, 0.75, 1.0)  # shares of an episode's time for the cut-short study


def mdd_of(se: float, confidence: float = 0.95) -> float:
    """Return the difference a two-sided paired test at ``confidence`` detects with 80 % power."""
    from scipy.stats import norm

    return (float(norm.ppf(1.0 - (1.0 - confidence) / 2.0)) + Z_POWER_80) * se


def design_se(sigma: Mapping[str, float], counts: Mapping[str, float]) -> float:
    """Return the SE (points) of the mean over strata of each stratum's mean paired difference.

    ``sigma[h]``: the per-episode spread of the difference in stratum h (points); ``counts[h]``
    its episodes.
    """
    h = len(sigma)
    return math.sqrt(sum(sigma[s] ** 2 / counts[s] for s in sigma)) / h


def neyman(sigma: Mapping[str, float], cost: Mapping[str, float], total_cost: float) -> dict[str, float]:
    """Return Neyman's counts at ``total_cost``: n_h proportional to sigma_h / sqrt(c_h)."""
    weight = {s: sigma[s] / math.sqrt(cost[s]) for s in sigma}
    scale = total_cost / sum(weight[s] * cost[s] for s in sigma)
    return {s: scale * weight[s] for s in sigma}


def joint_optimum(
    sigmas: Sequence[Mapping[str, float]], cost: Mapping[str, float], total_cost: float
) -> dict[str, float]:
    """Return the counts at ``total_cost`` that minimise the largest of the tracks' SEs."""
    from scipy.optimize import minimize

    strata = list(cost)
    c = np.array([cost[s] for s in strata])

    def worst(log_n: np.ndarray) -> float:
        n = np.exp(log_n)
        n *= total_cost / float(n @ c)
        return max(design_se(sig, dict(zip(strata, n, strict=True))) for sig in sigmas)

    start = np.log(np.full(len(strata), total_cost / c.sum()))
    best = minimize(worst, start, method="Nelder-Mead", options={"maxiter": 20000, "xatol": 1e-6})
    n = np.exp(best.x)
    n *= total_cost / float(n @ c)
    return dict(zip(strata, (float(v) for v in n), strict=True))


def pairs_of(names: Sequence[str]) -> list[tuple[str, str]]:
    """Return every pair of ``names``, each once, in order."""
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]


def measure(db: str | Path, per_stratum: int = 16) -> dict[str, Any]:
    """Return per track and stratum the pairs' spreads, per stratum the cost, and the cut-short scores."""
    from zoe_env.leaderboard import report, scoring
    from zoe_env.leaderboard.entries import default_specs
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    suite = on_tuning_seeds(load_suite(), TUNING_BASES["audit"], per_stratum)
    subs = [parse_submission(s) for s in default_specs()]
    keys = {(ep.stratum, ep.case, ep.seed) for ep in suite.episodes()}
    store = Store(db)
    # the version holding the most of these episodes (a rule's change moves the version, not the rows)
    held = [
        [
            r
            for r in store.rows(v, None, purpose="evaluate")
            if (r["stratum"], r["case_name"], r["seed"]) in keys
        ]
        for v in store.suite_versions(purpose="evaluate")
    ]
    store.close()
    rows = max(held, key=len, default=[])
    if not rows:
        raise SystemExit(
            f"{db} holds no episode of {suite.name} on the audit's tuning seeds: collect them first"
        )
    labels = [ep.stratum for ep in suite.episodes()]
    strata = list(dict.fromkeys(labels))
    cost: dict[str, list[float]] = defaultdict(list)
    per_episode: dict[tuple[str, str, int], float] = defaultdict(float)
    per_track: dict[tuple[str, str, str, int], float] = defaultdict(float)
    for r in rows:
        per_episode[(r["stratum"], r["case_name"], r["seed"])] += r["wall_s"]
        per_track[(r["track"], r["stratum"], r["case_name"], r["seed"])] += r["wall_s"]
    for (stratum, _, _), wall in per_episode.items():
        cost[stratum].append(wall)
    track_cost: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for (track, stratum, _, _), wall in per_track.items():
        track_cost[track][stratum].append(wall)
    out: dict[str, Any] = {
        "suite": suite.name,
        "tuning_base": TUNING_BASES["audit"],
        "per_stratum": per_stratum,
        "strata": strata,
        "cost_s": {s: float(np.mean(cost[s])) for s in strata},
        # one episode of one track: its entries' runs and reference runs only
        "cost_s_by_track": {t: {s: float(np.mean(track_cost[t][s])) for s in strata} for t in suite.tracks},
        "tracks": {},
        "cut_short": {},
    }
    for track in suite.tracks:
        scores: dict[str, np.ndarray] = {}
        for sub in subs:
            if track not in sub.scored_tracks(suite.tracks):
                continue
            measured = report.entry_track(suite, track, sub, [r for r in rows if r["entry"] == sub.name])
            if measured is not None:
                scores[sub.name] = 100.0 * np.asarray(measured["scores"], dtype=float)
        sigma: dict[str, dict[str, float]] = {}
        for a, b in pairs_of(list(scores)):
            d = scores[a] - scores[b]
            sigma[f"{a} - {b}"] = {s: float(np.std(d[np.array(labels) == s], ddof=1)) for s in strata}
        out["tracks"][track] = {
            "entries": list(scores),
            "sigma": sigma,
            "scores": {k: v.tolist() for k, v in scores.items()},
        }
    # cut short: the heading error at a share of the episode's time, run against its reference
    track = "feedforward"
    names = out["tracks"][track]["entries"]
    seen = {
        (r["entry"], r["stratum"], r["case_name"], r["seed"], r["reference"]): r
        for r in rows
        if r["track"] == track
    }
    for share in CUT_SHARES:
        cut: dict[str, list[float]] = {}
        for name in names:
            values = []
            for ep in suite.episodes():
                run = seen.get((name, ep.stratum, ep.case, ep.seed, False))
                ref = seen.get((name, ep.stratum, ep.case, ep.seed, True))
                if share < 1.0 and run is not None and ref is not None:  # the episodes cut at step k
                    trace, ref_trace = run["trace"], ref["trace"]
                    k = max(0, min(len(trace), len(ref_trace)) - 1)
                    k = min(k, round(share * k))
                    run = {**run, "final_heading_error_deg": trace[k]}
                    ref = {**ref, "final_heading_error_deg": ref_trace[k]}
                values.append(100.0 * scoring.score_episode(suite.rule, track, run, ref).score)
            cut[name] = values
        pairs: dict[str, Any] = {}
        for a, b in pairs_of(names):
            d = np.asarray(cut[a]) - np.asarray(cut[b])
            pairs[f"{a} - {b}"] = {
                "sigma": {s: float(np.std(d[np.array(labels) == s], ddof=1)) for s in strata},
                "effect": float(np.mean([d[np.array(labels) == s].mean() for s in strata])),
            }
        out["cut_short"][f"{share:g}"] = pairs
    return out


def _median_pair_se(sigmas: Mapping[str, Mapping[str, float]], counts: Mapping[str, float]) -> float:
    return float(np.median([design_se(sig, counts) for sig in sigmas.values()]))


def _median_sigma(sigmas: Mapping[str, Mapping[str, float]], strata: Sequence[str]) -> dict[str, float]:
    """Return per stratum the median over pairs of the spread: the pair the MDD is read from."""
    return {s: float(np.median([sig[s] for sig in sigmas.values()])) for s in strata}


def designs(m: dict[str, Any], today: Mapping[str, int]) -> dict[str, Any]:
    """Return each design's counts, MDD per track, CPU-seconds and figure of merit."""
    strata, cost = m["strata"], m["cost_s"]
    budget = sum(today[s] * cost[s] for s in strata)  # today's CPU-seconds
    tracks = list(m["tracks"])
    med = {t: _median_sigma(m["tracks"][t]["sigma"], strata) for t in tracks}
    plans: dict[str, dict[str, float]] = {
        "heading-v1 (today)": {s: float(today[s]) for s in strata},
        "equal counts": {s: budget / sum(cost.values()) for s in strata},
    }
    for t in tracks:
        plans[f"Neyman for {t}"] = neyman(med[t], cost, budget)
    plans["joint optimum of both tracks"] = joint_optimum([med[t] for t in tracks], cost, budget)
    out: dict[str, Any] = {}
    for name, counts in plans.items():
        cpu = sum(counts[s] * cost[s] for s in strata)
        row: dict[str, Any] = {"counts": counts, "cpu_s": cpu, "tracks": {}}
        for t in tracks:
            mdd = mdd_of(_median_pair_se(m["tracks"][t]["sigma"], counts))
            row["tracks"][t] = {
                "mdd": mdd,
                "merit": mdd * math.sqrt(cpu),
                **{f"cpu_s_for_{g:g}": cpu * (mdd / g) ** 2 for g in TARGETS},
            }
        out[name] = row
    return out


def per_track_counts(m: dict[str, Any]) -> dict[str, Any]:
    """Return the CPU-seconds for both tracks to reach each MDD of :data:`TARGETS`: with one set of
    counts for both (the joint optimum, every episode run by every entry) and with each track its
    own episodes (Neyman on that track's own cost: a suite whose tracks draw separate seeds)."""
    strata, cost = m["strata"], m["cost_s"]
    tracks = list(m["tracks"])
    med = {t: _median_sigma(m["tracks"][t]["sigma"], strata) for t in tracks}
    budget = 1000.0  # any: the merit MDD x sqrt(CPU-s) does not depend on it
    shared = joint_optimum([med[t] for t in tracks], cost, budget)
    shared_merit = max(mdd_of(_median_pair_se(m["tracks"][t]["sigma"], shared)) for t in tracks) * math.sqrt(
        budget
    )
    own: dict[str, float] = {}
    for t in tracks:
        c = m["cost_s_by_track"][t]
        counts = neyman(med[t], c, budget)
        own[t] = mdd_of(_median_pair_se(m["tracks"][t]["sigma"], counts)) * math.sqrt(budget)
    return {
        f"{g:g}": {
            "shared_counts_cpu_s": (shared_merit / g) ** 2,
            "own_counts_cpu_s": {t: (own[t] / g) ** 2 for t in tracks},
        }
        for g in TARGETS
    }


def cut_short(m: dict[str, Any], today: Mapping[str, int]) -> dict[str, Any]:
    """Return per share of the episode's time and per feedforward pair: its effect, SE, CPU-seconds
    and SE x sqrt(CPU-seconds) / |effect| (lower is better), at heading-v1's counts.

    The cost is that share of today's (an upper bound on the saving: building the terrain and the
    settle are not cut).
    """
    strata, cost = m["strata"], m["cost_s"]
    counts = {s: float(today[s]) for s in strata}
    out: dict[str, Any] = {}
    for share, pairs in m["cut_short"].items():
        cpu = float(share) * sum(counts[s] * cost[s] for s in strata)
        out[share] = {}
        for pair, r in pairs.items():
            se = design_se(r["sigma"], counts)
            merit = se * math.sqrt(cpu) / abs(r["effect"]) if r["effect"] else math.inf
            out[share][pair] = {"effect": r["effect"], "se": se, "cpu_s": cpu, "merit": merit}
    return out


def table(m: dict[str, Any], d: dict[str, Any], cuts: dict[str, Any], split: dict[str, Any]) -> str:
    """Return the study's tables as Markdown (benchmarks/README.md carries them)."""
    strata = m["strata"]
    tracks = list(m["tracks"])
    lines = [
        f"Paired per-episode spread (points, the median pair) and cost of one episode of every "
        f"entry (CPU-s), {m['per_stratum']} tuning episodes a stratum:",
        "",
        "| stratum | " + " | ".join(f"spread, {t}" for t in tracks) + " | CPU-s an episode |",
        "|---|" + "---:|" * (len(tracks) + 1),
    ]
    med = {t: _median_sigma(m["tracks"][t]["sigma"], strata) for t in tracks}
    for s in strata:
        lines.append(
            f"| {s} | " + " | ".join(f"{med[t][s]:.1f}" for t in tracks) + f" | {m['cost_s'][s]:.1f} |"
        )
    lines += [
        "",
        "| design | episodes a stratum | CPU-s | "
        + " | ".join(f"MDD {t} | MDD x sqrt(CPU-s) {t} | CPU-h to MDD 4 / 2, {t}" for t in tracks)
        + " |",
        "|---|---|---:|" + "---:|---:|---:|" * len(tracks),
    ]
    for name, row in d.items():
        counts = " ".join(f"{row['counts'][s]:.0f}" for s in strata)
        cells = []
        for t in tracks:
            r = row["tracks"][t]
            cells.append(
                f"{r['mdd']:.1f} | {r['merit']:.0f} | "
                f"{r['cpu_s_for_4'] / 3600:.2f} / {r['cpu_s_for_2'] / 3600:.2f}"
            )
        lines.append(f"| {name} | {counts} | {row['cpu_s']:.0f} | " + " | ".join(cells) + " |")
    tracks_text = " + ".join(tracks)
    lines += [
        "",
        "Both tracks to one MDD: one set of counts for both (every entry runs every episode) against "
        "each track its own episodes (Neyman on its own cost), CPU-hours:",
        "",
        f"| MDD (points) | shared counts | own counts, {tracks_text} | own counts, in all |",
        "|---:|---:|---:|---:|",
    ]
    for g, r in split.items():
        own = r["own_counts_cpu_s"]
        lines.append(
            f"| {float(g):.0f} | {r['shared_counts_cpu_s'] / 3600:.2f} | "
            + " + ".join(f"{own[t] / 3600:.2f}" for t in tracks)
            + f" | {sum(own.values()) / 3600:.2f} |"
        )
    lines += [
        "",
        "Feedforward, heading-v1's counts, episodes cut short (the heading error at a share of each "
        "episode's time; the cost that share of today's, an upper bound on the saving):",
        "",
        "| share of the episode | pair | effect (points) | SE | CPU-s | SE x sqrt(CPU-s) / effect |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for share, pairs in cuts.items():
        for pair, r in pairs.items():
            lines.append(
                f"| {float(share):.2f} | {pair} | {r['effect']:.1f} | {r['se']:.2f} | {r['cpu_s']:.0f} | "
                f"{r['merit']:.1f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--db", default=str(DEFAULT_DB), help="the store of benchmarks/audit_power.py collect")
    p.add_argument("--per-stratum", type=int, default=16)
    p.add_argument("--json", metavar="PATH", help="write the study as JSON")
    args = p.parse_args(argv)
    from zoe_env.leaderboard.suite import load_suite

    today = {name: len(st.episodes()) for name, st in load_suite().strata.items()}  # counts, not seeds
    m = measure(args.db, args.per_stratum)
    d = designs(m, today)
    cuts = cut_short(m, today)
    split = per_track_counts(m)
    print(table(m, d, cuts, split))
    if args.json:
        for track in m["tracks"].values():
            track.pop("scores")
        Path(args.json).write_text(
            json.dumps({"measured": m, "designs": d, "cut_short": cuts, "per_track_counts": split}, indent=1)
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
