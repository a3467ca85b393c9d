"""Leaderboard reports from stored rows: scores, CIs, rank groups, pairs, per-stratum cells, plots.

:func:`build_report` applies the suite's rule to the rows (the rows hold raw measurements, so
a change of rule rescores without re-running) and returns the JSON document; :func:`to_table`
and :func:`to_markdown` render it; :func:`plot` writes its figures.
"""

from __future__ import annotations

import ast
import copy
import datetime as _dt
import hashlib
import json
import math
import os
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from zoe_env.leaderboard import scoring
from zoe_env.leaderboard.submission import Submission
from zoe_env.leaderboard.suite import Suite

__all__ = [
    "build_report",
    "computing_code",
    "readme_block",
    "sandbox_line",
    "scoring_hash",
    "to_json",
    "to_markdown",
    "to_table",
    "write_readme_table",
]

PROFILE_POINTS = 25  # tolerances of the performance profiles, log-spaced from the floor to the cap


def computing_code(source: str, roots: Sequence[str] = ("build_report",)) -> str:
    """Return the code of ``source`` that ``roots`` reach: the top-level functions and constants
    they name, transitively, as ASTs without docstrings (comments and layout do not count).

    What renders a report (tables, Markdown, plots) is not reached from :func:`build_report`, so
    a change of formatting keeps the stamp; a change of what the report computes moves it.
    """
    tree = ast.parse(source)
    defs: dict[str, ast.stmt] = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            defs[node.name] = node
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name):
                    defs[target.id] = node
    seen: list[str] = []
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen or name not in defs:
            continue
        seen.append(name)
        todo += [n.id for n in ast.walk(defs[name]) if isinstance(n, ast.Name)]
    parts = []
    for name in sorted(seen):
        node = defs[name]
        if isinstance(node, ast.FunctionDef | ast.ClassDef) and ast.get_docstring(node) is not None:
            node = copy.copy(node)
            node.body = node.body[1:] or [ast.Pass()]
        parts.append(ast.dump(node, annotate_fields=False, include_attributes=False))
    return "\n".join(parts)


def scoring_hash(suite: Suite) -> str:
    """Return a hash of the scoring rule and the code that computes scores: it changes when they can.

    The code is ``scoring`` (whole) and what :func:`build_report` reaches in this module
    (:func:`computing_code`); the renderers are not in it.
    """
    h = hashlib.sha256()
    h.update(
        json.dumps({f.name: getattr(suite.rule, f.name) for f in fields(suite.rule)}, sort_keys=True).encode()
    )
    h.update(Path(str(scoring.__file__)).read_bytes())
    h.update(computing_code(Path(__file__).read_text()).encode())
    return h.hexdigest()[:12]


def _episode_key(row: dict[str, Any]) -> tuple[str, str, int, bool]:
    return row["stratum"], row["case_name"], int(row["seed"]), bool(row["reference"])


def entry_track(
    suite: Suite,
    track: str,
    sub: Submission,
    rows: Sequence[dict[str, Any]],
    episodes: Sequence[Any] | None = None,
) -> dict[str, Any] | None:
    """Return one entry's measurements on ``track``, in the order of ``episodes`` (the suite's), or None."""
    seen_track = "feedforward" if sub.feedforward_only and "feedforward" in sub.tracks else track
    by_key = {_episode_key(r): r for r in rows if r["track"] == seen_track}
    episodes = suite.episodes() if episodes is None else episodes
    heading: list[float | None] = []
    scores: list[float] = []
    out: dict[str, list[Any]] = defaultdict(list)
    missing = 0
    for ep in episodes:
        run, ref = (
            by_key.get((ep.stratum, ep.case, ep.seed, False)),
            by_key.get((ep.stratum, ep.case, ep.seed, True)),
        )
        scored = scoring.score_episode(suite.rule, track, run, ref)
        missing += scored.failure == "missing"
        heading.append(scored.heading_error_deg)
        scores.append(scored.score)
        out["failure"].append(scored.failure)
        out["rms_cross_track_m"].append(scored.rms_cross_track_m)
        for name in ("max_cross_track_m", "time_s", "energy_per_metre_j", "action_smoothness"):
            out[name].append(run[name] if run and run["completed"] else None)  # the store's names
        out["wall_s"].append(sum(float(r["wall_s"]) for r in (run, ref) if r is not None))
    if missing:
        return None
    return {"heading": heading, "scores": np.asarray(scores), **out}


def _mean(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def _median(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def _track_report(
    suite: Suite, track: str, subs: Sequence[Submission], rows: dict[str, list[dict[str, Any]]]
) -> dict[str, Any]:
    measured: dict[str, dict[str, Any]] = {}
    partial = []
    for sub in subs:
        if track not in sub.scored_tracks(suite.tracks):
            continue
        m = entry_track(suite, track, sub, rows.get(sub.name, []))
        if m is None:
            partial.append(sub.name)
        else:
            measured[sub.name] = m
    episodes = suite.episodes()
    labels = [ep.stratum for ep in episodes]
    scores, pairs = scoring.compare({n: m["scores"] for n, m in measured.items()}, labels, suite.rule)
    ranks = scoring.holm_rank_groups(list(measured), pairs)
    rule = suite.rule
    taus = np.geomspace(rule.heading_floor_deg, rule.heading_cap_deg, PROFILE_POINTS).tolist()
    tail = 100.0 * (1.0 - rule.confidence) / 2.0
    codes = np.unique(np.asarray(labels), return_inverse=True)[1]
    idx = scoring.resample_indices(codes, rule.bootstrap_resamples, rule.bootstrap_seed)
    entries: list[dict[str, Any]] = []
    for name, m in measured.items():
        strata = {}
        for stratum in suite.strata:
            cols = [i for i, lab in enumerate(labels) if lab == stratum]
            s = m["scores"][cols]
            boot = 100.0 * m["scores"][idx[:, cols]].mean(axis=1)
            low, high = np.percentile(boot, [tail, 100.0 - tail])
            h = [m["heading"][i] for i in cols]
            strata[stratum] = {
                "n": len(cols),
                "score": float(100.0 * s.mean()),
                "ci95": [float(low), float(high)],
                "deterministic": bool(np.ptp(s) == 0.0),
                "mean_abs_final_heading_error_deg": _mean(h),
                "median_abs_final_heading_error_deg": _median(h),
                "rms_cross_track_m": _mean([m["rms_cross_track_m"][i] for i in cols]),
                "failures": dict(Counter(m["failure"][i] for i in cols if m["failure"][i] is not None)),
            }
        entries.append(
            {
                "entry": name,
                "score": scores[name].score,
                "score_ci95": list(scores[name].ci),
                "rank_group": ranks[name],
                "completion": float(np.mean([f is None for f in m["failure"]])),
                "failures": dict(Counter(f for f in m["failure"] if f is not None)),
                "median_abs_final_heading_error_deg": _median(m["heading"]),
                "mean_abs_final_heading_error_deg": _mean(m["heading"]),
                "rms_cross_track_m": _mean(m["rms_cross_track_m"]),
                "max_cross_track_m": max((v for v in m["max_cross_track_m"] if v is not None), default=None),
                "mean_time_s": _mean(m["time_s"]),
                "energy_per_metre_j": _mean(m["energy_per_metre_j"]),
                "action_smoothness": _mean(m["action_smoothness"]),
                "profile": scoring.performance_profile(m["heading"], taus),
                "strata": strata,
            }
        )
    entries.sort(key=lambda e: (int(e["rank_group"]), -float(e["score"]), str(e["entry"])))
    mdd = scoring.min_detectable_difference(pairs, rule.confidence)
    # the worker seconds of the ranked entries' runs and reference runs (one core each; an
    # episode a feedforward-only entry shares between tracks counts on each)
    cpu_s = float(sum(sum(m["wall_s"]) for m in measured.values()))
    return {
        "entries": entries,
        "partial": partial,
        "episode_cpu_s": cpu_s,
        "mdd_x_sqrt_cpu_s": None if mdd is None else mdd * math.sqrt(cpu_s),
        "pairs": [
            {
                "a": c.a,
                "b": c.b,
                "diff": c.diff,
                "ci95": list(c.ci),
                "poi": c.poi,
                "p": c.p,
                "significant": c.significant,
            }
            for c in pairs
        ],
        "min_detectable_difference": mdd,
        "profile_tolerances_deg": taus,
        "_scores": {n: m["scores"] for n, m in measured.items()},
    }


def _audit(
    suite: Suite,
    track: str,
    subs: Sequence[Submission],
    measured: dict[str, Any],
    audit_rows: Sequence[dict[str, Any]],
    audits: dict[str, list[tuple[str, str, int]]],
    references: Sequence[str],
) -> list[dict[str, Any]]:
    """Return each entry's audit on ``track``: fixed and fresh scores, the test, whether flagged.

    ``references`` names the honest entries (the shipped baselines) whose scores on the same fixed
    and fresh episodes the test may pair an entry with.
    """
    from zoe_env.leaderboard.suite import Episode

    out = []
    labels = [ep.stratum for ep in suite.episodes()]
    by_name = {sub.name: sub for sub in subs}

    def fresh_scores(of: Submission, episodes: list[Episode]) -> Any:
        mine = [r for r in audit_rows if r["entry"] == of.name and r["code_hash"] == of.code_hash]
        return entry_track(suite, track, of, mine, episodes)

    for sub in subs:
        entry = next((e for e in measured["entries"] if e["entry"] == sub.name), None)
        fresh_eps = [Episode(st, c, seed) for st, c, seed in audits.get(sub.name, [])]
        if entry is None or not fresh_eps:
            continue
        fresh = fresh_scores(sub, fresh_eps)
        if fresh is None:
            continue
        paired = {}
        for name in references:
            ref = by_name.get(name)
            if ref is None or name == sub.name or name not in measured["_scores"]:
                continue
            ref_fresh = fresh_scores(ref, fresh_eps)
            if ref_fresh is not None:
                paired[name] = (measured["_scores"][name], ref_fresh["scores"])
        fresh_labels = [e.stratum for e in fresh_eps]
        seed = int.from_bytes(
            hashlib.sha256(json.dumps([track, audits[sub.name]]).encode()).digest()[:4], "little"
        )
        test = scoring.audit_test(
            measured["_scores"][sub.name], labels, fresh["scores"], fresh_labels, paired, seed=seed
        )
        out.append(
            {
                "entry": sub.name,
                "fixed": 100.0 * float(np.mean(measured["_scores"][sub.name])),
                "fresh": 100.0 * float(np.mean(fresh["scores"])),
                "gap": test.gap,
                "reference": test.reference,
                "p_mean": test.p_mean,
                "p_rank": test.p_rank,
                "flagged": test.flagged,
                "fresh_episodes": len(fresh_eps),
            }
        )
    return out


def build_report(
    suite: Suite,
    rows: Sequence[dict[str, Any]],
    submissions: Sequence[Submission],
    stress_rows: Sequence[dict[str, Any]] = (),
    audit_rows: Sequence[dict[str, Any]] = (),
    audits: dict[str, list[tuple[str, str, int]]] | None = None,
    sandbox: dict[str, Any] | None = None,
    references: Sequence[str] = (),
) -> dict[str, Any]:
    """Return the report of one suite version: each track's ranked entries, pairs and cells.

    Only the suite's own scored episodes are ranked; ``stress_rows`` (the stress list's episodes,
    completion only) are reported beside them; ``audit_rows`` and ``audits`` (each entry's fresh
    episodes) give the fresh-seed audit, paired where it helps with the ``references`` (honest
    entries of the run); ``sandbox`` is what the policies' sandbox applies.
    """
    if any(r["suite_version"] != suite.version for r in rows):
        raise ValueError("rows of another suite version cannot be ranked with this one")
    scored = {(ep.stratum, ep.case, ep.seed) for ep in suite.episodes()}
    by_entry: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if (r["stratum"], r["case_name"], int(r["seed"])) in scored:
            by_entry[r["entry"]].append(r)
    tracks = {t: _track_report(suite, t, submissions, by_entry) for t in suite.tracks}
    audit = {
        t: _audit(suite, t, submissions, tracks[t], audit_rows, audits or {}, references)
        for t in suite.tracks
    }
    for t in tracks.values():
        t.pop("_scores")
    stress = []
    for ep in suite.stress():
        done = {
            r["entry"]: bool(r["completed"])
            for r in stress_rows
            if (r["stratum"], r["case_name"], int(r["seed"])) == (ep.stratum, ep.case, ep.seed)
            and not r["reference"]
        }
        stress.append({"stratum": ep.stratum, "case": ep.case, "seed": ep.seed, "completed": done})
    some = next((r for r in rows), None)
    return {
        "suite": suite.name,
        "version": suite.version,
        "scoring_hash": scoring_hash(suite),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d"),
        "versions": some["versions"] if some else {},
        "episodes_per_track": len(suite.episodes()),
        "tracks": tracks,
        "stress": stress,
        "audit": audit,
        "sandbox": sandbox or {},
    }


QUICK_BANNER = (
    "quick smoke run: one episode a stratum, two entries; it shows that the pipeline runs and claims "
    "no rank, no significance and no resolution"
)


def smoke(report: dict[str, Any]) -> dict[str, Any]:
    """Return a quick run's report: its numbers without ranks, pairs, audit or minimum detectable
    difference (one episode a stratum supports none of them), marked ``"quick": true``."""
    out = copy.deepcopy(report)
    out["quick"] = True
    out["audit"] = {}
    for t in out["tracks"].values():
        for e in t["entries"]:
            e["rank_group"] = "-"
        t["entries"].sort(key=lambda e: (-float(e["score"]), str(e["entry"])))
        t["pairs"] = []
        t["min_detectable_difference"] = None
        t["mdd_x_sqrt_cpu_s"] = None
    return out


def resolution_line(t: dict[str, Any]) -> str:
    """Return what a track's resolution cost: its episodes' CPU-seconds and MDD x sqrt(CPU-s)."""
    merit = t.get("mdd_x_sqrt_cpu_s")
    return (
        f"from {t.get('episode_cpu_s', 0.0):,.0f} CPU-seconds of episodes (each worker's seconds, one core "
        f"each); MDD x sqrt(CPU-s) {'-' if merit is None else f'{merit:.0f}'}, lower is better"
    )


@dataclass(frozen=True)
class Column:
    """One column of a track's ranked table, in every format (text, Markdown, HTML).

    ``key`` is the field of a report's entry; ``kind`` says how it is shown: ``"number"``
    (``spec``, "-" for None), ``"name"`` (as it is), ``"ci"`` (a [low, high] pair in ``spec``),
    ``"failures"`` (a count per failure class).
    """

    title: str
    key: str
    spec: str = ""
    kind: str = "number"


# The ranked table's columns, in order: every renderer shows these and only these, so adding a
# column to the leaderboard is one line here (tests/test_leaderboard.py compares the formats).
RANK_COLUMNS: tuple[Column, ...] = (
    Column("rank", "rank_group", "d"),
    Column("entry", "entry", kind="name"),
    Column("score", "score", ".1f"),
    Column("95 % CI", "score_ci95", ".1f", kind="ci"),
    Column("completion", "completion", ".0%"),
    Column("median |final heading error| (deg)", "median_abs_final_heading_error_deg", ".3f"),
    Column("RMS cross-track (m)", "rms_cross_track_m", ".3f"),
    Column("max cross-track (m)", "max_cross_track_m", ".3f"),
    Column("energy (J/m)", "energy_per_metre_j", ".0f"),
    Column("smoothness", "action_smoothness", ".4f"),
    Column("failures", "failures", kind="failures"),
)


def cell(column: Column, entry: dict[str, Any]) -> str:
    """Return ``entry``'s value of ``column`` as text (every format's cell, before its escaping)."""
    value = entry[column.key]
    if column.kind == "name":
        return str(value)
    if column.kind == "ci":
        return f"[{format(value[0], column.spec)}, {format(value[1], column.spec)}]"
    if column.kind == "failures":
        return _failures(value)
    if isinstance(value, str):  # a placeholder in a number's place (a quick run's rank "-")
        return value
    return _fmt(value, column.spec)


def _fmt(value: float | None, spec: str) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and not math.isfinite(value))
        else format(value, spec)
    )


def _failures(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "-"


def _gap(audit_row: dict[str, Any]) -> str:
    """Return an audit row's fixed - fresh gap, its pairing and p-values, as every renderer prints it."""
    paired = audit_row["reference"] or "its own scores"
    return (
        f"{audit_row['gap']:+.1f} (tested on {paired}: p {audit_row['p_mean']:.3f} mean, "
        f"{audit_row['p_rank']:.3f} ranks)"
    )


def sandbox_line(box: dict[str, Any]) -> str:
    """Return what the sandbox enforced (after its Landlock name) in words, as every renderer prints it."""
    limits = box.get("limits") or {}
    memory = limits.get("memory_bytes")
    shown = f"{memory / 2**30:g} GiB" if isinstance(memory, int | float) else "-"
    return (
        f"ABI {box.get('landlock_abi')}; filesystem {box.get('filesystem')}; network {box.get('network')}; "
        f"signals {box.get('signals')}; namespaces {box.get('namespaces', '-')}; capabilities "
        f"{box.get('capabilities', '-')}; memory {shown} ({limits.get('mechanism', '-')}), CPU "
        f"{limits.get('cpu_seconds', '-')} s"
    )


def _completed_by(stress_row: dict[str, Any]) -> str:
    """Return which reference controllers completed a stress episode, as both renderers print it."""
    return ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in sorted(stress_row["completed"].items())) or "-"


def _header(report: dict[str, Any]) -> str:
    packages = ", ".join(f"{k} {v}" for k, v in sorted(report["versions"].items()))
    return (
        f"suite {report['version']}, scoring {report['scoring_hash']}, {report['episodes_per_track']} "
        "episodes "
        f"per track (each with its reference run), {report['date']}; {packages}"
    )


def to_table(report: dict[str, Any]) -> str:
    """Return the report as text for stdout: per track the ranked table, the cells, the pairs."""
    lines = [_header(report)]
    if report.get("quick"):
        lines.insert(0, f"QUICK: {QUICK_BANNER}")
    for track, t in report["tracks"].items():
        entries = t["entries"]
        wide = max([12, *(len(e["entry"]) for e in entries)])
        table = [[cell(c, e) for c in RANK_COLUMNS] for e in entries]
        widths = [max([len(c.title), *(len(row[i]) for row in table)]) for i, c in enumerate(RANK_COLUMNS)]

        def line(values: Sequence[str], widths: Sequence[int] = widths) -> str:
            return "  ".join(
                v.ljust(w) if c.kind in ("name", "failures") else v.rjust(w)
                for v, w, c in zip(values, widths, RANK_COLUMNS, strict=True)
            ).rstrip()

        lines += ["", f"== {track} ==", line([c.title for c in RANK_COLUMNS])]
        lines += [line(row) for row in table]
        for name in t["partial"]:
            lines.append(f"   -  {name:<{wide}} (partial: not every episode is stored; not ranked)")
        if t["min_detectable_difference"] is not None:
            lines.append(
                f"rank: 1 + the entries significantly better (paired bootstrap, Holm, 95 %); minimum "
                "detectable "
                f"difference {t['min_detectable_difference']:.1f} points (80 % power), {resolution_line(t)}"
            )
        if entries:
            strata = list(entries[0]["strata"])
            first = max(14, *(len(s) for s in strata)) + 1
            width = max(19, wide + 2)
            lines += ["", "per stratum: score [95 % CI] (n)"]
            lines.append(f"{'stratum':<{first}}" + "".join(f"{e['entry']:>{width}}" for e in entries))
            for s in strata:
                cells = []
                for e in entries:
                    c = e["strata"][s]
                    mark = "*" if c["deterministic"] else ""
                    cells.append(
                        f"{c['score']:.1f} [{c['ci95'][0]:.0f},{c['ci95'][1]:.0f}]{mark}".rjust(width)
                    )
                lines.append(f"{s:<{first}}" + "".join(cells))
            counts = [c["n"] for c in entries[0]["strata"].values()]
            lines.append(
                f"(n = {min(counts)}-{max(counts)} episodes a stratum; * every episode scored the same)"
            )
        if t["pairs"]:
            lines += ["", "pairs: a - b in points [95 % paired CI], P(a > b), Holm-significant"]
            for p in t["pairs"]:
                sig = "yes" if p["significant"] else "no"
                lines.append(
                    f"  {p['a']} - {p['b']}: {p['diff']:+.1f} [{p['ci95'][0]:+.1f}, {p['ci95'][1]:+.1f}], "
                    f"P {p['poi']:.2f}, {sig}"
                )
    for track, rows_ in report.get("audit", {}).items():
        if rows_:
            lines += [
                "",
                f"fresh-seed audit, {track}: fixed - fresh score in points; flagged when a permutation "
                f"test's p is at most {scoring.AUDIT_ALPHA / 2:g}",
            ]
            for a in rows_:
                mark = "  FLAGGED" if a["flagged"] else ""
                lines.append(
                    f"  {a['entry']}: fixed {a['fixed']:.1f}, fresh {a['fresh']:.1f} "
                    f"({a['fresh_episodes']} episodes), "
                    f"gap {_gap(a)}{mark}"
                )
    box = report.get("sandbox") or {}
    if box:
        lines += [
            "",
            f"sandbox: landlock {sandbox_line(box)}",
        ]
    if report["stress"]:
        lines += ["", "stress list (no reference controller completes these; not scored): completed by"]
        for s in report["stress"]:
            done = _completed_by(s)
            lines.append(f"  {s['stratum']}/{s['case']} seed {s['seed']}: {done}")
    return "\n".join(lines)


def to_markdown(report: dict[str, Any], tracks: Sequence[str] | None = None, detail: bool = True) -> str:
    """Return the report as Markdown: per track the ranked table and, with ``detail``, the cells.

    ``detail`` adds the per-stratum cells, the pairwise tests, the fresh-seed audit, the sandbox
    and the stress list (``docs/leaderboard.md``); without it, the ranked tables alone (the README's).
    """
    out = [f"_{_header(report)}_"]
    if report.get("quick"):
        out = [f"> **Quick.** This is a {QUICK_BANNER}.", "", *out]
    for track, t in report["tracks"].items():
        if tracks is not None and track not in tracks:
            continue
        entries = t["entries"]
        out += [
            "",
            f"**{track}**",
            "",
            "| " + " | ".join(_md(c.title) for c in RANK_COLUMNS) + " |",
            "|" + "".join("---|" if c.kind in ("name", "failures") else "---:|" for c in RANK_COLUMNS),
        ]
        out += ["| " + " | ".join(_md(cell(c, e)) for c in RANK_COLUMNS) + " |" for e in entries]
        if t["min_detectable_difference"] is not None:
            out += [
                "",
                "Score: 0-100, the mean over strata of bounded per-episode scores (a failure 0). Rank: 1 + "
                "the entries significantly better (paired bootstrap, Holm-corrected, 95 %); the minimum "
                f"detectable difference is {t['min_detectable_difference']:.1f} points"
                # the README's table (no detail) stays digit for digit the same from a rerun: no timings
                + (f" (80 % power), {resolution_line(t)}." if detail else "."),
            ]
        if detail and entries:
            out += _markdown_cells(entries, t["pairs"])
    if detail:
        out += _markdown_integrity(report)
    return "\n".join(out) + "\n"


def _md(text: str) -> str:
    """Return ``text`` as a Markdown table cell: its pipes escaped."""
    return text.replace("|", "\\|")


def _markdown_cells(entries: list[dict[str, Any]], pairs: list[dict[str, Any]]) -> list[str]:
    names = [e["entry"] for e in entries]
    out = [
        "",
        "Per stratum: score [95 % CI] (* every episode scored the same).",
        "",
        "| stratum | n | " + " | ".join(names) + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    for s, first in entries[0]["strata"].items():
        cells = []
        for e in entries:
            c = e["strata"][s]
            mark = "\\*" if c["deterministic"] else ""
            cells.append(f"{c['score']:.1f} [{c['ci95'][0]:.0f}, {c['ci95'][1]:.0f}]{mark}")
        out.append(f"| {s} | {first['n']} | " + " | ".join(cells) + " |")
    if pairs:
        out += [
            "",
            "| a - b | difference [95 % paired CI] | P(a > b) | Holm-significant |",
            "|---|---:|---:|---|",
        ]
        for pr in pairs:
            out.append(
                f"| {pr['a']} - {pr['b']} | {pr['diff']:+.1f} [{pr['ci95'][0]:+.1f}, {pr['ci95'][1]:+.1f}] | "
                f"{pr['poi']:.2f} | {'yes' if pr['significant'] else 'no'} |"
            )
    return out


def _markdown_integrity(report: dict[str, Any]) -> list[str]:
    out: list[str] = []
    for track, rows_ in report.get("audit", {}).items():
        if rows_:
            out += [
                "",
                f"**Fresh-seed audit, {track}**: fixed - fresh score in points; flagged when a permutation "
                f"test's p is at most {scoring.AUDIT_ALPHA / 2:g} (`docs/trust-model.md`).",
                "",
                "| entry | fixed | fresh (episodes) | gap (test) | flagged |",
                "|---|---:|---:|---:|---|",
            ]
            for a in rows_:
                out.append(
                    f"| {a['entry']} | {a['fixed']:.1f} | {a['fresh']:.1f} ({a['fresh_episodes']}) | "
                    f"{_gap(a)} | "
                    f"{'yes' if a['flagged'] else 'no'} |"
                )
    box = report.get("sandbox") or {}
    if box:
        out += [
            "",
            f"**Sandbox**: Landlock {sandbox_line(box)}.",
        ]
    if report["stress"]:
        out += ["", "**Stress list** (no reference controller completes these; not scored):", ""]
        for s in report["stress"]:
            done = _completed_by(s)
            out.append(f"- {s['stratum']}/{s['case']} seed {s['seed']}: completed by {done}")
    return out


README_BEGIN = "<!-- zoe leaderboard --readme: the feedforward track -->"
README_END = "<!-- end of the generated table -->"


def readme_block(path: str | Path, first: str = README_BEGIN, last: str = README_END) -> tuple[str, str]:
    """Return the text of ``path`` before its generated block's ``first`` line and after its ``last``.

    Raises ``ValueError`` naming the markers when ``path`` lacks either of them, in order.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    begin, end = text.find(first), text.find(last)
    if begin < 0 or end < begin:
        raise ValueError(f"{path} has no generated block: expected the line {first!r}, then {last!r}")
    return text[:begin], text[end + len(last) :]


def write_readme_table(report: dict[str, Any], path: str | Path) -> None:
    """Replace the block between the README's markers with the feedforward track's ranked table.

    Raises ``ValueError`` naming the markers when ``path`` lacks either of them.
    """
    head, tail = readme_block(path)
    table = to_markdown(report, ["feedforward"], detail=False)
    Path(path).write_text(f"{head}{README_BEGIN}\n{table}{README_END}{tail}", encoding="utf-8")


def to_json(report: dict[str, Any]) -> str:
    """Return the report as JSON."""
    return json.dumps(report, indent=2, default=str)


def plot(report: dict[str, Any], directory: str) -> list[str]:
    """Write, per track, per-stratum scores with CIs and the performance profiles as PNGs."""
    from zoe_env._plotting import pyplot, save

    plt = pyplot()
    os.makedirs(directory, exist_ok=True)
    written = []
    for track, t in report["tracks"].items():
        entries = t["entries"]
        if not entries:
            continue
        strata = list(entries[0]["strata"])
        fig, ax = plt.subplots(figsize=(max(6, 1.0 * len(strata)), 4))
        width = 0.8 / len(entries)
        for k, e in enumerate(entries):
            means = [e["strata"][s]["score"] for s in strata]
            lows = [m - e["strata"][s]["ci95"][0] for m, s in zip(means, strata, strict=True)]
            highs = [e["strata"][s]["ci95"][1] - m for m, s in zip(means, strata, strict=True)]
            xs = np.arange(len(strata)) + k * width
            ax.bar(xs, means, width, yerr=[lows, highs], capsize=2, label=e["entry"])
        ax.set_xticks(np.arange(len(strata)) + 0.4 - width / 2)
        ax.set_xticklabels(strata, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("stratum score (0-100)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{report['version']}: {track}")
        ax.legend(fontsize=7)
        written.append(save(fig, os.path.join(directory, f"strata_{track}.png"), dpi=110))
        fig, ax = plt.subplots(figsize=(6, 4))
        for e in entries:
            ax.plot(t["profile_tolerances_deg"], e["profile"], label=e["entry"])
        ax.set_xscale("log")
        ax.set_xlabel("tolerance: |final heading error| against the reference run (deg)")
        ax.set_ylabel("fraction of episodes within it")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"performance profile: {track}")
        written.append(save(fig, os.path.join(directory, f"profile_{track}.png"), dpi=110))
    return written
