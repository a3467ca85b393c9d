"""Control variates for the suite: does what an episode's seed draws predict the paired difference?

``python benchmarks/control_variates.py [--db runs/audit-power.db] [--json benchmarks/control_variates.json]``
reads the same store as ``benchmarks/suite_design.py`` (the default entries on heading-v1's
strata rebuilt on the audit's tuning seeds, 16 episodes a stratum) and asks, per stratum and
pair of entries, how much of the spread of the paired per-episode score difference a regression
on the episode's own draws removes. A covariate is worth carrying into a suite only if it is
free (a function of the seed, not of any entry's run) and its mean over the stratum's seeds can
be computed without physics; the leaderboard would then score ``d - beta (x - mean x)``, an
unbiased difference with a smaller spread.

The covariates, all read at the episode's reset (no step driven): the command's speed and signed
curvature; the drawn terrain's fields that its case varies (a step's height and skew, a side
slope's angle), signed and unsigned; the heights under the two wheel tracks along the commanded
path (their RMS about the start, their mean rise between points 0.25 m apart, the RMS of the
left-right difference: the roll the terrain asks of the axles); the randomisation's draws
(friction, mass, latency). Only covariates that vary within a stratum are tried. For
comparison, the same estimate with another default entry's score on the same episode as the
covariate (not free: its mean over the stratum would have to be known from many more episodes).

The estimate is honest about selection: for each held-out episode, the covariate and its beta
are chosen on the stratum's other episodes (a nested leave-one-out), and the figure is the
held-out residuals' mean square over the plain difference's variance (the variance ratio; 1
means no help, below 1 a gain). The MDD with control variates scales each stratum's spread by
the square root of its ratio (taken as 1 where the nested fit does worse than none), at
heading-v1's counts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import suite_design  # type: ignore[import-not-found]

SPACING = 0.25  # m between the points at which the wheel tracks' heights are read (assumed)


def covariates(env_id: str, kwargs: dict[str, Any], seed: int) -> dict[str, float]:
    """Return the episode's free covariates: what its seed draws, read at reset."""
    import gymnasium as gym

    from zoe_env.geometry import ZOE

    env = gym.make(env_id, **kwargs)
    try:
        env.reset(seed=seed)
        u: Any = env.unwrapped
        sim = u.backend.sim
        hf = sim.heightfield
        cfg = hf.config
        radius = float(u.turn_radius)
        out = {"speed": float(u.speed), "curvature": 0.0 if math.isinf(radius) else 1.0 / radius}
        vary = (
            (kwargs.get("terrain") or {}).get("vary", {}) if isinstance(kwargs.get("terrain"), dict) else {}
        )
        for name, spec in vary.items():
            value = getattr(cfg, name)
            if isinstance(value, str):  # a choice: which of them, by its index
                out[name] = float(list(spec).index(value))
                continue
            out[name] = float(value)
            out[f"abs_{name}"] = abs(float(value))
        length = float(u.config.episode.length)
        s = np.arange(0.0, length + 1e-9, SPACING)
        if math.isinf(radius):
            px, py, heading = s, np.zeros_like(s), np.zeros_like(s)
        else:
            heading = s / radius
            px, py = radius * np.sin(heading), radius * (1.0 - np.cos(heading))
        half = 0.5 * ZOE.axle_width
        tracks = []
        for side in (1.0, -1.0):
            xs = cfg.start_x + px - side * half * np.sin(heading)
            ys = py + side * half * np.cos(heading)
            tracks.append(np.array([_height(hf, x, y) for x, y in zip(xs, ys, strict=True)]))
        left, right = tracks
        mid = 0.5 * (left + right)
        out["rms_height"] = float(np.sqrt(np.mean((mid - mid[0]) ** 2)))
        out["rise"] = float(np.mean(np.abs(np.diff(mid))))
        out["rms_left_right"] = float(np.sqrt(np.mean((left - right) ** 2)))
        out["friction"] = sim.friction_scale
        out["mass"] = sim.mass_scale
        out["latency"] = float(u.backend.latency)
        return out
    finally:
        env.close()


def _height(hf: Any, x: float, y: float) -> float:
    try:
        return float(hf.height_at(x, y))
    except ValueError:  # off the map (the path's end on a short map): NaN, and nested_ratio
        return float("nan")  # then leaves out every covariate read from these heights


def nested_ratio(d: np.ndarray, x: dict[str, np.ndarray]) -> tuple[float, dict[str, int]]:
    """Return the held-out variance ratio of ``d`` adjusted by one covariate chosen without the
    held-out episode, and how often each covariate was chosen."""
    names = [k for k, v in x.items() if np.all(np.isfinite(v)) and np.ptp(v) > 0]
    n = len(d)
    residuals, chosen = [], dict.fromkeys(names, 0)
    for i in range(n):
        keep = np.arange(n) != i
        best, best_err = None, float(np.var(d[keep], ddof=1))  # no covariate: the plain mean
        for name in names:
            err = _loo_error(d[keep], x[name][keep])
            if err < best_err:
                best, best_err = name, err
        if best is None:
            residuals.append(d[i] - d[keep].mean())
            continue
        chosen[best] += 1
        beta, alpha = _fit(d[keep], x[best][keep])
        residuals.append(d[i] - (alpha + beta * x[best][i]))
    plain = float(np.var(d, ddof=1))
    return (float(np.mean(np.square(residuals))) / plain if plain > 0 else 1.0), chosen


def _fit(d: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    xc = x - x.mean()
    beta = float(xc @ (d - d.mean()) / (xc @ xc)) if xc @ xc > 0 else 0.0
    return beta, float(d.mean() - beta * x.mean())


def _loo_error(d: np.ndarray, x: np.ndarray) -> float:
    n = len(d)
    errs = []
    for i in range(n):
        keep = np.arange(n) != i
        beta, alpha = _fit(d[keep], x[keep])
        errs.append(d[i] - (alpha + beta * x[i]))
    return float(np.mean(np.square(errs)))


def measure(db: str | Path, per_stratum: int = 16) -> dict[str, Any]:
    """Return per track, pair and stratum the nested variance ratio, and the designs' MDDs."""
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    m = suite_design.measure(db, per_stratum)
    suite = on_tuning_seeds(load_suite(), TUNING_BASES["audit"], per_stratum)
    episodes = suite.episodes()
    labels = np.array([ep.stratum for ep in episodes])
    cases = [suite.case(ep.stratum, ep.case) for ep in episodes]
    cov_rows = [covariates(c.env_id, c.kwargs, ep.seed) for c, ep in zip(cases, episodes, strict=True)]
    today = {name: len(st.episodes()) for name, st in load_suite().strata.items()}
    out: dict[str, Any] = {"per_stratum": per_stratum, "strata": m["strata"], "tracks": {}}
    for track, t in m["tracks"].items():
        scores = {k: np.asarray(v, dtype=float) for k, v in t["scores"].items()}
        pairs: dict[str, Any] = {}
        for a, b in suite_design.pairs_of(list(scores)):
            d = scores[a] - scores[b]
            per: dict[str, Any] = {}
            for s in m["strata"]:
                mask = labels == s
                rows = [cov_rows[k] for k in np.flatnonzero(mask)]
                x = {name: np.array([r.get(name, np.nan) for r in rows]) for name in rows[0]}
                ratio, chosen = nested_ratio(d[mask], x)
                others = {c: v[mask] for c, v in scores.items() if c not in (a, b)}
                per[s] = {
                    "sigma": float(np.std(d[mask], ddof=1)),
                    "ratio": ratio,
                    "chosen": {k: v for k, v in chosen.items() if v},
                    # another entry's score on the same episode, were its mean known (not free)
                    "ratio_other_entries": nested_ratio(d[mask], others)[0] if others else None,
                }
            plain_se = suite_design.design_se({s: per[s]["sigma"] for s in per}, today)
            cv_se = suite_design.design_se(
                {s: per[s]["sigma"] * math.sqrt(min(1.0, per[s]["ratio"])) for s in per}, today
            )
            pairs[f"{a} - {b}"] = {
                "strata": per,
                "mdd": suite_design.mdd_of(plain_se),
                "mdd_cv": suite_design.mdd_of(cv_se),
            }
        out["tracks"][track] = pairs
    return out


def table(m: dict[str, Any]) -> str:
    """Return the study as Markdown: per track, the median pair's ratio per stratum and the MDDs."""
    strata = m["strata"]
    lines = [
        "| track | pairs | " + " | ".join(strata) + " | MDD, heading-v1's counts | with control variates |",
        "|---|---:|" + "---:|" * (len(strata) + 2),
    ]
    for track, pairs in m["tracks"].items():
        ratios = {s: float(np.median([p["strata"][s]["ratio"] for p in pairs.values()])) for s in strata}
        mdd = float(np.median([p["mdd"] for p in pairs.values()]))
        mdd_cv = float(np.median([p["mdd_cv"] for p in pairs.values()]))
        lines.append(
            f"| {track} | {len(pairs)} | "
            + " | ".join(f"{ratios[s]:.2f}" for s in strata)
            + f" | {mdd:.1f} | {mdd_cv:.1f} |"
        )
        others = [p["strata"][s]["ratio_other_entries"] for p in pairs.values() for s in strata]
        if all(r is not None for r in others):
            lines.append(
                f"| {track}, another entry's score as the covariate | {len(pairs)} | "
                + " | ".join(
                    f"{float(np.median([p['strata'][s]['ratio_other_entries'] for p in pairs.values()])):.2f}"
                    for s in strata
                )
                + " | | |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--db", default=str(suite_design.DEFAULT_DB), help="the store of audit_power.py collect")
    p.add_argument("--per-stratum", type=int, default=16)
    p.add_argument("--json", metavar="PATH", help="write the study as JSON")
    args = p.parse_args(argv)
    m = measure(args.db, args.per_stratum)
    print(table(m))
    if args.json:
        Path(args.json).write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
