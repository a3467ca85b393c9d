"""Score trained agents beside their bases on tuning seeds, and report them over training seeds.

``python agents/evaluate_agents.py --group NAME=RUN[,RUN...] [--group ...] [--ablation
REF=RUN[,RUN...]] [--part NAME=REF:RUN[,REF:RUN...]] [--per-stratum N] [--json PATH]
[--markdown PATH]``. Every stratum of heading-v1 is rebuilt on the agents' tuning seeds
(``TUNING_BASES["agents"]``: never an evaluation seed) and the leaderboard's own runner scores
each agent (``residual:RUN``, in its sandbox) and each group's base on it, by the suite's rule.
A group is one configuration trained on several seeds; its report gives, as rliable does for RL
results, every seed's score, their mean and spread, the interquartile mean over seeds x episodes
and a stratified bootstrap CI over seeds and episodes, and the paired difference from the base
with its CI. An ablation compares runs that each change one part of the reference run's
configuration with that run, paired episode by episode; a part over seeds pools such pairs, one
a training seed, into the mean difference with a bootstrap CI over seeds and episodes. The store
(``--db``) keeps every episode, so a rerun costs seconds.
"""

from __future__ import annotations

import argparse
import functools
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent


def _groups(texts: list[str]) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for text in texts:
        name, sep, runs = text.partition("=")
        if not sep or not runs:
            raise SystemExit(f"--group expects NAME=RUN[,RUN...], got {text!r}")
        out[name] = [Path(r) for r in runs.split(",")]
    return out


def _strata(labels: list[str]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Return each episode's stratum code and, per code, the episodes' indices."""
    codes = np.unique(np.asarray(labels), return_inverse=True)[1]
    return codes, [np.flatnonzero(codes == c) for c in range(codes.max() + 1)]


def seed_spread(
    per_seed: dict[str, np.ndarray], labels: list[str], resamples: int = 4000, seed: int = 0
) -> dict[str, Any]:
    """Return rliable-style aggregates of a configuration's episode scores, one row per training seed.

    ``per_seed`` maps a run to its episode scores (in [0, 1], all in the order of ``labels``, the
    episodes' strata). The score is 100 x the mean over strata of the stratum's mean, as the
    leaderboard's; the bootstrap resamples training seeds and, within each stratum, episodes.
    """
    from rliable import metrics

    from zoe_env.leaderboard.scoring import mean_over_strata

    runs = list(per_seed)
    matrix = np.stack([per_seed[r] for r in runs])  # seeds x episodes
    codes, strata = _strata(labels)

    def score(m: np.ndarray) -> float:  # every seed weighs the same in each stratum's mean
        return float(mean_over_strata(m.mean(axis=0), codes))

    rng = np.random.default_rng(seed)
    boot = np.empty(resamples)
    for i in range(resamples):
        rows = rng.integers(0, len(runs), len(runs))
        cols = np.concatenate([rng.choice(c, c.size) for c in strata])
        sample = matrix[rows][:, cols]
        relabel = codes[cols]
        boot[i] = mean_over_strata(sample.mean(axis=0), relabel)
    per_run = {r: score(matrix[[i]]) for i, r in enumerate(runs)}
    return {
        "per_seed": per_run,
        "mean": float(np.mean(list(per_run.values()))),
        "spread": [float(min(per_run.values())), float(max(per_run.values()))],
        "iqm": float(100.0 * metrics.aggregate_iqm(matrix)),
        "score": score(matrix),
        "ci95": [float(v) for v in np.percentile(boot, [2.5, 97.5])],
    }


def _parts(texts: list[str]) -> dict[str, list[tuple[Path, Path]]]:
    out: dict[str, list[tuple[Path, Path]]] = {}
    for name, runs in _groups(texts).items():
        pairs = []
        for text in runs:
            ref, sep, run = str(text).partition(":")
            if not sep or not ref or not run:
                raise SystemExit(f"--part {name}: each pair is REF:RUN, got {str(text)!r}")
            pairs.append((Path(ref), Path(run)))
        out[name] = pairs
    return out


def part_effect(
    pairs: dict[str, tuple[np.ndarray, np.ndarray]],
    labels: list[str],
    resamples: int = 4000,
    seed: int = 0,
) -> dict[str, Any]:
    """Return a part's effect over training seeds: the mean of (run - reference) score.

    ``pairs`` maps a training seed's label to (reference scores, run scores) over the same
    episodes (in [0, 1], in the order of ``labels``). The score is the suite's (100 x the mean
    over strata); the bootstrap resamples seed pairs and, within each stratum, episodes, the
    same episodes for a run and its reference, so the difference stays paired.
    """
    keys = list(pairs)
    ref = np.stack([pairs[k][0] for k in keys])
    run = np.stack([pairs[k][1] for k in keys])
    _, strata = _strata(labels)

    def score(m: np.ndarray, cols: list[np.ndarray]) -> np.ndarray:
        per_seed: np.ndarray = 100.0 * np.stack([m[:, c].mean(axis=1) for c in cols]).mean(axis=0)
        return per_seed

    per_seed = score(run, strata) - score(ref, strata)
    rng = np.random.default_rng(seed)
    boot = np.empty(resamples)
    for i in range(resamples):
        rows = rng.integers(0, len(keys), len(keys))
        cols = [rng.choice(c, c.size) for c in strata]
        boot[i] = float(np.mean(score(run[rows], cols) - score(ref[rows], cols)))
    return {
        "per_seed": {k: float(d) for k, d in zip(keys, per_seed, strict=True)},
        "mean": float(per_seed.mean()),
        "ci95": [float(v) for v in np.percentile(boot, [2.5, 97.5])],
    }


def pass_rule(
    per_seed: dict[str, np.ndarray], base: np.ndarray, labels: list[str], resamples: int = 4000, seed: int = 0
) -> dict[str, Any]:
    """Return a configuration's verdict by the pass rule, against its base on the same episodes.

    ``per_seed`` maps a training seed's run to its episode scores and ``base`` holds the base's
    (in [0, 1], in the order of ``labels``). It passes when the mean over strata of (agent -
    base), pooled over seeds, has its paired 95 % CI above 0 and no stratum's paired CI lies
    wholly below 0; each CI is :func:`part_effect`'s bootstrap over seeds and episodes.
    """
    overall = part_effect({r: (base, s) for r, s in per_seed.items()}, labels, resamples, seed)
    strata: dict[str, dict[str, Any]] = {}
    for stratum in dict.fromkeys(labels):
        idx = [i for i, label in enumerate(labels) if label == stratum]
        effect = part_effect(
            {r: (base[idx], s[idx]) for r, s in per_seed.items()}, [stratum] * len(idx), resamples, seed
        )
        strata[stratum] = {"mean": effect["mean"], "ci95": effect["ci95"]}
    below = [st for st, e in strata.items() if e["ci95"][1] < 0.0]
    reasons = []
    if not overall["ci95"][0] > 0.0:
        reasons.append(
            f"the mean over strata's paired 95 % CI [{overall['ci95'][0]:+.1f}, "
            f"{overall['ci95'][1]:+.1f}] is not above 0"
        )
    if below:
        reasons.append("wholly below the base on " + ", ".join(below))
    return {
        "seeds": len(per_seed),
        "episodes": len(labels),
        "mean": overall["mean"],
        "ci95": overall["ci95"],
        "strata": strata,
        "passes": not reasons,
        "why": "; ".join(reasons) if reasons else "passes",
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the evaluation, print and write the report; return it."""
    from zoe_env.leaderboard import report as rep
    from zoe_env.leaderboard import scoring
    from zoe_env.leaderboard.entries import baselines_dir
    from zoe_env.leaderboard.runner import evaluate, plan, progress_bar
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds
    from zoe_env.residual import ResidualConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--group", action="append", default=[], metavar="NAME=RUN[,RUN...]")
    p.add_argument(
        "--ablation",
        action="append",
        default=[],
        metavar="REF=RUN[,RUN...]",
        help="each RUN changes one part of REF's configuration; each is paired with REF",
    )
    p.add_argument(
        "--part",
        action="append",
        default=[],
        metavar="NAME=REF:RUN[,REF:RUN...]",
        help="one part's effect over training seeds: each RUN changes it in REF, one pair a seed",
    )
    p.add_argument("--per-stratum", type=int, default=3, help="tuning seeds per stratum (default 3)")
    p.add_argument("--db", default="runs/agents-tuning.db", help="the store of tuning episodes")
    p.add_argument("--workers", type=int)
    p.add_argument("--json", help="write the report as JSON")
    p.add_argument("--markdown", help="write the report as Markdown")
    p.add_argument(
        "--readme",
        help="also put the Markdown in this file's generated block (agents/README.md's), between "
        "the begin and end lines",
    )
    args = p.parse_args(argv)
    groups = _groups(args.group)
    ablations = {Path(ref): runs for ref, runs in _groups(args.ablation).items()}
    parts = _parts(args.part)
    for pairs in parts.values():
        for ref, run in pairs:  # a part's pairs are scored as ablations of their references
            ablations.setdefault(ref, [])
            if run not in ablations[ref]:
                ablations[ref].append(run)
    if not groups and not ablations:
        p.error("give at least one --group, --ablation or --part")
    if args.readme:
        _around_block(Path(args.readme))  # refuses a file without the block before the evaluation
    suite = on_tuning_seeds(load_suite("heading-v1"), TUNING_BASES["agents"], args.per_stratum)
    bases: dict[str, str] = {}
    subs = []
    for name, runs in groups.items():
        configs = {ResidualConfig.load(r) for r in runs}
        base_names = {(c.base, c.track) for c in configs}
        if len(base_names) != 1:
            raise SystemExit(f"group {name}: its runs sit on different bases or tracks: {sorted(base_names)}")
        bases[name] = next(iter(base_names))[0]
        subs += [parse_submission(f"residual:{r}") for r in runs]
    for ref, runs in ablations.items():
        configs = {ResidualConfig.load(r) for r in [ref, *runs]}
        if len({(c.base, c.track) for c in configs}) != 1:
            raise SystemExit(f"ablation of {ref}: its runs sit on different bases or tracks")
        bases[str(ref)] = next(iter(configs)).base
        subs += [parse_submission(f"residual:{r}") for r in [ref, *runs]]
    subs = list({s.name: s for s in subs}.values())
    subs += [parse_submission(str(baselines_dir() / f"{b}.py")) for b in sorted(set(bases.values()))]
    names = [s.name for s in subs]
    if len(set(names)) != len(names):
        raise SystemExit(f"two entries share a name: {names}; name each run's folder apart")
    store = Store(args.db)
    tasks = plan(subs, suite, store)
    evaluate(tasks, store, args.workers, progress=progress_bar("tasks"))
    rows = store.rows(suite.version, {s.name: s.code_hash for s in subs}, purpose="suite")
    store.close()
    report = rep.build_report(suite, rows, subs)
    by_entry: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_entry[r["entry"]].append(r)
    labels = [ep.stratum for ep in suite.episodes()]
    out: dict[str, Any] = {
        "suite": suite.version,
        "per_stratum": args.per_stratum,
        "groups": {},
        "ablations": {},
        "parts": {},
    }
    sub_of = {s.name: s for s in subs}

    @functools.cache  # each run is read once, however many comparisons it enters
    def entry_scores(entry: str, track: str) -> np.ndarray:
        m = rep.entry_track(suite, track, sub_of[entry], by_entry[entry])
        assert m is not None, entry
        return np.asarray(m["scores"])

    def paired(a: str, sa: np.ndarray, b: str, sb: np.ndarray) -> dict[str, Any]:
        _, pairs = scoring.compare({a: sa, b: sb}, labels, suite.rule)
        return {"diff": pairs[0].diff, "ci95": list(pairs[0].ci)}

    for ref, runs in ablations.items():
        track = ResidualConfig.load(ref).track
        base = bases[str(ref)]
        ref_scores = entry_scores(ref.name, track)
        base_scores = entry_scores(base, track)
        out["ablations"][ref.name] = {
            "track": track,
            "base": base,
            "base_score": float(scoring.mean_over_strata(base_scores, labels)),
            "ref_score": float(scoring.mean_over_strata(ref_scores, labels)),
            "runs": {
                r.name: {
                    "score": float(scoring.mean_over_strata(entry_scores(r.name, track), labels)),
                    "vs_ref": paired(r.name, entry_scores(r.name, track), ref.name, ref_scores),
                    "vs_base": paired(r.name, entry_scores(r.name, track), base, base_scores),
                }
                for r in runs
            },
        }
    for name, pairs in parts.items():
        track = ResidualConfig.load(pairs[0][0]).track
        effect = part_effect(
            {
                f"{ref.name}:{run.name}": (entry_scores(ref.name, track), entry_scores(run.name, track))
                for ref, run in pairs
            },
            labels,
        )
        out["parts"][name] = {"track": track, **effect}
    for name, runs in groups.items():
        track = ResidualConfig.load(runs[0]).track
        base = bases[name]

        per_seed = {r.name: entry_scores(r.name, track) for r in runs}
        base_scores = entry_scores(base, track)
        spread = seed_spread(per_seed, labels)
        diffs = {run: paired(run, s, base, base_scores) for run, s in per_seed.items()}
        verdict = pass_rule(per_seed, base_scores, labels)
        track_report = report["tracks"][track]
        cells = {e["entry"]: e for e in track_report["entries"]}
        out["groups"][name] = {
            "track": track,
            "base": base,
            "base_score": cells[base]["score"],
            **spread,
            "paired_with_base": diffs,
            "pass_rule": verdict,
            "strata": {
                e: {
                    st: {k: c[k] for k in ("score", "ci95", "mean_abs_final_heading_error_deg")}
                    for st, c in cells[e]["strata"].items()
                }
                for e in [*per_seed, base]
            },
        }
    text = _markdown(out)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    if args.markdown:
        Path(args.markdown).write_text(text + "\n", encoding="utf-8")
    if args.readme:
        write_block(Path(args.readme), text)
    return out


README_BEGIN = "<!-- agents/evaluate_agents.py --readme: begin -->"
README_END = "<!-- agents/evaluate_agents.py --readme: end -->"


def _around_block(path: Path) -> tuple[str, str]:
    """Return the text of ``path`` before and after its generated block (the leaderboard's splitter)."""
    from zoe_env.leaderboard.report import readme_block as split

    try:
        return split(path, README_BEGIN, README_END)
    except ValueError as err:
        raise SystemExit(str(err)) from None


def readme_block(path: Path) -> str:
    """Return the generated block of ``path`` (between :data:`README_BEGIN` and :data:`README_END`)."""
    head, tail = _around_block(path)
    text = path.read_text(encoding="utf-8")
    return text[len(head) + len(README_BEGIN) : len(text) - len(tail) - len(README_END)].strip("\n")


def write_block(path: Path, markdown: str) -> None:
    """Replace the generated block of ``path`` by ``markdown``."""
    head, tail = _around_block(path)
    path.write_text(f"{head}{README_BEGIN}\n{markdown}\n{README_END}{tail}", encoding="utf-8")


def _diff(d: dict[str, Any]) -> str:
    return f"{d['diff']:+.1f} [{d['ci95'][0]:+.1f}, {d['ci95'][1]:+.1f}]"


def _markdown(out: dict[str, Any]) -> str:
    lines = [
        f"tuning suite {out['suite']}, {out['per_stratum']} seeds a stratum (never evaluation seeds)",
        "",
    ]
    for name, g in out["groups"].items():
        lines += [
            f"### {name} ({g['track']} track, on {g['base']})",
            "",
            "| | score |",
            "|---|---:|",
            f"| {g['base']} (the base) | {g['base_score']:.1f} |",
        ]
        for run, s in g["per_seed"].items():
            lines.append(f"| {run} | {s:.1f} ({_diff(g['paired_with_base'][run])} vs base) |")
        lines += [
            f"| over seeds | mean {g['mean']:.1f} (spread {g['spread'][0]:.1f}-{g['spread'][1]:.1f}); "
            f"IQM {g['iqm']:.1f}; {g['score']:.1f} [{g['ci95'][0]:.1f}, {g['ci95'][1]:.1f}] |",
            "",
        ]
        v = g.get("pass_rule")
        if v is not None:
            lines += [
                f"Pass rule, {v['seeds']} seeds x {v['episodes']} episodes, agent - base "
                "with its paired 95 % CI: "
                f"{_diff({'diff': v['mean'], 'ci95': v['ci95']})} over strata; "
                + ", ".join(
                    f"{st} {_diff({'diff': e['mean'], 'ci95': e['ci95']})}" for st, e in v["strata"].items()
                )
                + f". **{'passes' if v['passes'] else 'fails'}**"
                + ("" if v["passes"] else f": {v['why']}")
                + ".",
                "",
            ]
        strata = list(next(iter(g["strata"].values())))
        entries = list(g["strata"])
        lines.append("| stratum | " + " | ".join(entries) + " |")
        lines.append("|---|" + "---:|" * len(entries))
        for st in strata:
            cells = []
            for e in entries:
                c = g["strata"][e][st]
                err = c["mean_abs_final_heading_error_deg"]
                cells.append(f"{c['score']:.1f} ({err:.2f}°)" if err is not None else f"{c['score']:.1f}")
            lines.append(f"| {st} | " + " | ".join(cells) + " |")
        lines.append("")
    for ref, a in out["ablations"].items():
        lines += [
            f"### ablation of {ref} ({a['track']} track, on {a['base']}; paired 95 % CIs)",
            "",
            "| run | score | vs the reference run | vs the base |",
            "|---|---:|---:|---:|",
            f"| {a['base']} (the base) | {a['base_score']:.1f} | | |",
            f"| {ref} (the reference) | {a['ref_score']:.1f} | | |",
        ]
        for run, r in a["runs"].items():
            lines.append(f"| {run} | {r['score']:.1f} | {_diff(r['vs_ref'])} | {_diff(r['vs_base'])} |")
        lines.append("")
    if out.get("parts"):
        lines += [
            "### parts over training seeds (run - reference, bootstrap 95 % CI over seeds x episodes)",
            "",
            "| part | per seed | mean [95 % CI] |",
            "|---|---|---:|",
        ]
        for name, e in out["parts"].items():
            seeds = ", ".join(f"{k} {d:+.1f}" for k, d in e["per_seed"].items())
            lines.append(f"| {name} | {seeds} | {_diff({'diff': e['mean'], 'ci95': e['ci95']})} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
