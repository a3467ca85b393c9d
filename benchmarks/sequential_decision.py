"""Time to a decision: what ``zoe leaderboard --entry X --against Y`` costs, and how often it errs.

``python benchmarks/sequential_decision.py [--db runs/audit-power.db] [--json PATH]`` takes the
default entries' paired per-episode score differences on heading-v1's strata rebuilt on the
audit's tuning seeds (the store ``python benchmarks/audit_power.py collect`` fills, 16 episodes a
stratum, read by ``benchmarks/suite_design.py``'s ``measure``) and simulates the sequential test
of :mod:`zoe_env.leaderboard.sequential` on rounds drawn from them: each round one episode of
every stratum, drawn with replacement from that stratum's 16 differences after the pair's own
mean is taken out (so the true difference is 0) and a difference ``delta`` put back. Per track
and true difference it prints, for each boundary shape and for the fixed design (one t test at
the same alpha after the last round), the share of comparisons decided and their mean rounds, and
the largest share decided the wrong way. A round costs the entry its run and reference run of
one episode a stratum; the other entry's rows come from the store.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DELTAS = (0.0, 2.0, 4.0, 6.0, 8.0, 12.0)  # true differences, points
SHAPES = (0.0, 0.25, 0.5)  # Wang-Tsiatis boundary shapes: O'Brien-Fleming, between, Pocock
TRIALS = 20_000


def _draws(differences: np.ndarray, labels: np.ndarray, strata: list[str]) -> list[np.ndarray]:
    """Return each stratum's paired differences, centred on the pair's mean over strata."""
    per = [differences[labels == s] for s in strata]
    centre = float(np.mean([p.mean() for p in per]))
    return [p - centre for p in per]


def study(db: str | Path, trials: int = TRIALS) -> dict[str, Any]:
    """Return, per track and pair, each boundary's and the fixed test's decisions at each true difference."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from suite_design import measure  # type: ignore[import-not-found]

    from zoe_env.leaderboard.sequential import SEQUENTIAL_ALPHA, rounds, simulate
    from zoe_env.leaderboard.suite import load_suite

    m = measure(db)
    max_rounds = len(rounds(load_suite().episodes()))
    strata = list(m["strata"])
    labels = np.repeat(np.array(strata), m["per_stratum"])
    n_entries = sum(len(t["entries"]) for t in m["tracks"].values())
    # one entry's run and reference run of one episode of each stratum (cost_s sums every entry's)
    round_cost = sum(m["cost_s"].values()) / n_entries
    out: dict[str, Any] = {
        "suite": m["suite"],
        "tuning_base": m["tuning_base"],
        "per_stratum": m["per_stratum"],
        "max_rounds": max_rounds,
        "alpha": SEQUENTIAL_ALPHA,
        "trials": trials,
        "shapes": list(SHAPES),
        "round_cpu_s": round_cost,
        "tracks": {},
    }
    for track, data in m["tracks"].items():
        names = data["entries"]
        pairs: dict[str, Any] = {}
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                d = np.asarray(data["scores"][a]) - np.asarray(data["scores"][b])
                per = _draws(d, labels, strata)
                rows = []
                for delta in DELTAS:

                    def draw(
                        rng: np.random.Generator,
                        size: tuple[int, int],
                        per: list[np.ndarray] = per,
                        delta: float = delta,
                    ) -> np.ndarray:
                        picks = [p[rng.integers(len(p), size=size)] for p in per]
                        return delta + np.mean(picks, axis=0)

                    row: dict[str, Any] = {
                        "delta": delta,
                        "fixed": simulate(draw, max_rounds, trials, 11, fixed=True),
                    }
                    for shape in SHAPES:
                        row[f"shape_{shape:g}"] = simulate(draw, max_rounds, trials, 7, shape=shape)
                    rows.append(row)
                sd = float(np.sqrt(np.sum([np.var(p, ddof=1) for p in per])) / len(per))
                # each stratum's centred differences: tests/ draws its null rounds from them
                centred = [[round(float(x), 3) for x in p] for p in per]
                pairs[f"{a} - {b}"] = {"round_sd": sd, "rows": rows, "centred_differences": centred}
        out["tracks"][track] = pairs
    return out


def table(s: dict[str, Any]) -> str:
    """Return the study as Markdown: per track, the median over its pairs of each cell."""
    lines = [
        f"{s['suite']} on tuning seeds ({s['per_stratum']} a stratum), {s['max_rounds']} rounds of one "
        f"episode a stratum, alpha {s['alpha']} two-sided, {s['trials']} simulated comparisons a cell; "
        f"a round costs the entry {s['round_cpu_s']:.0f} CPU-s. Each cell: decided (%) / mean rounds, "
        "the median over the track's pairs.",
        "",
    ]
    keys = ["fixed", *(f"shape_{x:g}" for x in s["shapes"])]
    heads = ["fixed design (one look)", *(f"shape {x:g}" for x in s["shapes"])]
    for track, pairs in s["tracks"].items():
        sds = [p["round_sd"] for p in pairs.values()]
        lines += [
            f"**{track}** ({len(pairs)} pairs; s.d. of a round's difference "
            f"{min(sds):.1f}-{max(sds):.1f} points)",
            "",
            "| true difference (points) | "
            + " | ".join(heads)
            + " | worst pair: any decision at 0, else the wrong one |",
            "|---:|" + "---:|" * (len(heads) + 1),
        ]
        for k, delta in enumerate(pairs[next(iter(pairs))]["rows"]):
            cells = []
            for key in keys:
                got = [p["rows"][k][key] for p in pairs.values()]
                decided = float(np.median([g["better"] + g["worse"] for g in got]))
                spent = float(np.median([g["mean_rounds"] for g in got]))
                cells.append(f"{100 * decided:.1f} % / {spent:.1f}")
            cell = [p["rows"][k][key] for p in pairs.values() for key in keys]
            worst = max(g["better"] + g["worse"] if delta["delta"] == 0 else g["worse"] for g in cell)
            wrong = f"{100 * worst:.2f} %"
            lines.append(f"| {delta['delta']:g} | " + " | ".join(cells) + f" | {wrong} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the study, print its tables and write its JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--db", default=str(ROOT / "runs" / "audit-power.db"))
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "sequential_decision.json"))
    p.add_argument("--trials", type=int, default=TRIALS)
    args = p.parse_args(argv)
    s = study(args.db, args.trials)
    Path(args.json).write_text(json.dumps(s, indent=1) + "\n", encoding="utf-8")
    print(table(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
