"""The fresh-seed audit's power: how often it flags a cheat of a given size, and an honest entry.

``python benchmarks/audit_power.py collect [--per-stratum N] [--workers N]`` drives the default
entries over heading-v1's strata rebuilt on tuning seeds (the audit's own block, never an
evaluation seed) and writes every episode's score to ``tests/data/audit-episodes.json``: the
pool the simulation draws fixed and fresh episodes from. It resumes from its store.

``python benchmarks/audit_power.py simulate [--audits N]`` runs the audit's rule
(:func:`zoe_env.leaderboard.scoring.audit_test`) on simulated audits: each draw splits every
stratum's pool at random into the suite's fixed episodes and the audit's fresh ones; an honest
entry scores its own scores on both, a cheater its own on the fresh ones and better ones on the
fixed. It prints the table that ``docs/trust-model.md`` carries.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

POOL = Path(__file__).resolve().parents[1] / "tests" / "data" / "audit-episodes.json"


def collect(per_stratum: int, workers: int | None, db: str) -> dict[str, Any]:
    """Run the default entries on tuning seeds; return their pool of per-episode scores."""
    from zoe_env.leaderboard.entries import default_specs
    from zoe_env.leaderboard.runner import evaluate, plan, progress_bar
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    suite = on_tuning_seeds(load_suite(), TUNING_BASES["audit"], per_stratum)
    subs = [parse_submission(s) for s in default_specs()]
    store = Store(db)
    episodes = [(s.name, c, seed) for s in suite.strata.values() for c, seed in s.episodes()]
    evaluate(plan(subs, suite, store, episodes, purpose="evaluate"), store, workers, None, progress_bar())
    rows = store.rows(suite.version, {s.name: s.code_hash for s in subs}, purpose="evaluate")
    store.close()
    return pool_from_rows(suite, subs, rows, per_stratum)


def pool_from_rows(
    suite: Any, subs: list[Any], rows: list[dict[str, Any]], per_stratum: int
) -> dict[str, Any]:
    """Return the pool of per-episode scores of ``subs`` (by name) on ``suite``'s episodes."""
    from zoe_env.leaderboard import report
    from zoe_env.leaderboard.suite import TUNING_BASES

    out: dict[str, Any] = {
        "suite": suite.name,
        "tuning_base": TUNING_BASES["audit"],
        "per_stratum": per_stratum,
        "episodes": [[ep.stratum, ep.case, ep.seed] for ep in suite.episodes()],
        "tracks": {},
    }
    for track in suite.tracks:
        scores = {}
        for sub in subs:
            if track not in sub.scored_tracks(suite.tracks):
                continue
            mine = [r for r in rows if r["entry"] == sub.name]
            measured = report.entry_track(suite, track, sub, mine)
            if measured is not None:
                scores[sub.name] = [round(float(s), 6) for s in measured["scores"]]
        out["tracks"][track] = scores
    return out


def load_pool(path: Path = POOL) -> dict[str, Any]:
    """Return the collected pool of per-episode scores."""
    return dict(json.loads(path.read_text()))


def cheat_shift(scores: np.ndarray, points: float, room: float) -> np.ndarray:
    """Return the scores of an entry that closes the same share of every known episode's gap to a
    perfect score, the share that gains ``points`` on average where the mean gap is ``room``."""
    return scores + min(points / 100.0 / room, 1.0) * (1.0 - scores)


def cheat_perfect_or_fail(rng: np.random.Generator, n: int, perfect: float = 0.8) -> np.ndarray:
    """Return the scores of an entry perfect on a share ``perfect`` of the episodes it knows, else failing."""
    return (rng.random(n) < perfect).astype(float)


def simulate(
    pool: dict[str, Any],
    audits: int,
    fresh_per_stratum: int,
    fixed_per_stratum: int = 10,
    seed: int = 0,
    permutations: int = 999,
) -> list[dict[str, Any]]:
    """Return flag rates of the audit's rule: honest entries, shift cheats, the perfect-or-fail cheat."""
    from zoe_env.leaderboard.scoring import audit_test

    rng = np.random.default_rng(seed)
    labels = np.array([ep[0] for ep in pool["episodes"]])
    strata = list(dict.fromkeys(labels))
    cases: list[tuple[str, str, str, Any]] = []
    for track, entries in pool["tracks"].items():
        for name in entries:
            cases.append((track, name, "honest", None))
        if "heading_pi" in entries:
            for points in (4.0, 8.0, 12.0):
                cases.append((track, "heading_pi", f"cheats by {points:g} points", points))
        if "kinematic_3d" in entries and track == "feedforward":
            cases.append((track, "kinematic_3d", "perfect on 80 %, failing 20 %", "pof"))
    out = []
    for track, name, kind, how in cases:
        entries = {k: np.asarray(v) for k, v in pool["tracks"][track].items()}
        own = entries[name]
        refs = {k: v for k, v in entries.items() if k != name}
        flagged, gaps = 0, []
        for _ in range(audits):
            fixed_idx, fresh_idx = [], []
            for s in strata:
                idx = rng.permutation(np.flatnonzero(labels == s))
                fixed_idx += list(idx[:fixed_per_stratum])
                fresh_idx += list(idx[fixed_per_stratum : fixed_per_stratum + fresh_per_stratum])
            fixed = own[fixed_idx].copy()
            if isinstance(how, float):
                fixed = cheat_shift(fixed, how, float(np.mean(1.0 - own)))
            elif how == "pof":
                fixed = cheat_perfect_or_fail(rng, len(fixed_idx))
            result = audit_test(
                fixed,
                labels[fixed_idx],
                own[fresh_idx],
                labels[fresh_idx],
                {k: (v[fixed_idx], v[fresh_idx]) for k, v in refs.items()},
                permutations=permutations,
                seed=int(rng.integers(2**31)),
            )
            flagged += result.flagged
            gaps.append(100.0 * (fixed.mean() - own[fixed_idx].mean()))
        out.append(
            {
                "track": track,
                "entry": name,
                "kind": kind,
                "cheat_points": float(np.mean(gaps)),
                "fresh_per_stratum": fresh_per_stratum,
                "flag_rate": flagged / audits,
                "audits": audits,
            }
        )
    return out


def markdown(table: list[dict[str, Any]]) -> str:
    """Return the simulation's table as docs/trust-model.md shows it."""
    lines = [
        "| track | entry | audited as | cheat (points) | fresh a stratum | flagged [95 % CI] |",
        "|---|---|---|---:|---:|---:|",
    ]
    for row in table:
        low, high = flag_interval(row)
        lines.append(
            f"| {row['track']} | {row['entry']} | {row['kind']} | {row['cheat_points']:.1f} | "
            f"{row['fresh_per_stratum']} | {100 * row['flag_rate']:.1f} % "
            f"[{100 * low:.1f}, {100 * high:.1f}] |"
        )
    return "\n".join(lines)


def flag_interval(row: dict[str, Any]) -> tuple[float, float]:
    """Return the 95 % Clopper-Pearson interval of a row's flag rate."""
    from scipy.stats import binomtest

    ci = binomtest(round(row["flag_rate"] * row["audits"]), row["audits"]).proportion_ci(0.95)
    return float(ci.low), float(ci.high)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("collect", help="score the default entries on the audit's tuning seeds")
    c.add_argument("--per-stratum", type=int, default=16)
    c.add_argument("--workers", type=int)
    c.add_argument("--db", default="runs/audit-power.db")
    s = sub.add_parser("simulate", help="flag rates of the audit's rule on simulated audits")
    s.add_argument("--audits", type=int, default=500)
    s.add_argument("--fresh", type=int, nargs="+", default=[1, 2, 3])
    s.add_argument("--permutations", type=int, default=499)
    s.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    if args.what == "collect":
        Path(args.db).parent.mkdir(parents=True, exist_ok=True)
        pool = collect(args.per_stratum, args.workers, args.db)
        POOL.write_text(json.dumps(pool, indent=0, sort_keys=True) + "\n")
        print(f"wrote {POOL}")
        return 0
    pool = load_pool()
    table = []
    for m in args.fresh:
        table += simulate(pool, args.audits, m, permutations=args.permutations)
    print(markdown(table))
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
