"""Leaderboard reports: ranking, bootstrap confidence intervals, table, Markdown, JSON, plots."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from zoe_env.leaderboard.runner import FAILED_HEADING_PENALTY_DEG
from zoe_env.leaderboard.suite import Suite

__all__ = ["bootstrap_ci", "build_report", "to_json", "to_markdown", "to_table"]

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0  # fixed: scoring the same results twice gives identical intervals


def bootstrap_ci(values: Sequence[float]) -> tuple[float, float]:
    """Return the 95 % percentile-bootstrap interval of the mean of ``values``."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return (float(x.mean()), float(x.mean())) if x.size else (math.nan, math.nan)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    means = x[rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def _scenario_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    abs_final = [
        abs(r["final_heading_error_deg"])
        if r["status"] == "ok" and r["completed"]
        else FAILED_HEADING_PENALTY_DEG
        for r in rows
    ]
    signed = [r["final_heading_error_deg"] for r in rows if r["final_heading_error_deg"] is not None]
    rms = [r["rms_heading_error_deg"] for r in rows if r["rms_heading_error_deg"] is not None]
    xte = [r["max_cross_track_m"] for r in rows if r["max_cross_track_m"] is not None]
    energy = [r["energy_j"] for r in rows if r["energy_j"] is not None]
    low, high = bootstrap_ci(abs_final)
    return {
        "episodes": len(rows),
        "seeds": [r["seed"] for r in rows],
        "mean_abs_final_heading_error_deg": float(np.mean(abs_final)),
        "ci95": [low, high],
        "mean_final_heading_error_deg": float(np.mean(signed)) if signed else None,
        "rms_heading_error_deg": float(np.mean(rms)) if rms else None,
        "max_cross_track_m": float(np.max(xte)) if xte else None,
        "completion": float(np.mean([r["completed"] for r in rows])),
        "energy_j": float(np.mean(energy)) if energy else None,
        "failures": [{"seed": r["seed"], "reason": r["reason"]} for r in rows if not r["completed"]],
        "traces": {r["seed"]: r["trace"] for r in rows},
    }


def build_report(suite: Suite, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the ranked report of one suite version from its stored rows."""
    if any(r["suite_version"] != suite.version for r in rows):
        raise ValueError("rows of another suite version cannot be ranked with this one")
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        grouped[r["entry"]][r["scenario"]].append(r)
    entries = []
    for entry, by_scenario in grouped.items():
        scenarios = {
            name: {
                "env_id": suite.scenarios[name].env_id,
                "env_kwargs": suite.scenarios[name].kwargs,
                **_scenario_stats(by_scenario[name]),
            }
            for name in suite.scenarios
            if name in by_scenario
        }
        complete = set(scenarios) == set(suite.scenarios) and all(
            scenarios[n]["episodes"] == len(suite.scenarios[n].seeds) for n in suite.scenarios
        )
        score = float(np.mean([s["mean_abs_final_heading_error_deg"] for s in scenarios.values()]))
        rms = [
            s["rms_heading_error_deg"] for s in scenarios.values() if s["rms_heading_error_deg"] is not None
        ]
        versions = next(iter(by_scenario.values()))[0]["versions"]
        entries.append(
            {
                "entry": entry,
                "code_hash": next(iter(by_scenario.values()))[0]["code_hash"],
                "score_deg": score,
                "rms_heading_error_deg": float(np.mean(rms)) if rms else math.inf,
                "completion": float(np.mean([s["completion"] for s in scenarios.values()])),
                "complete_suite": complete,
                "scenarios": scenarios,
                "versions": versions,
            }
        )
    # rank: mean |final heading error| over scenarios, ties broken by RMS heading error
    entries.sort(key=lambda e: (not e["complete_suite"], e["score_deg"], e["rms_heading_error_deg"]))
    for rank, e in enumerate(entries, start=1):
        e["rank"] = rank
    return {
        "suite": suite.name,
        "suite_version": suite.version,
        "seeds": suite.episode_count(),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d"),
        "versions": entries[0]["versions"] if entries else {},
        "entries": entries,
    }


def _header(report: dict[str, Any]) -> str:
    v = report["versions"]
    packages = ", ".join(f"{k} {val}" for k, val in sorted(v.items()))
    head = f"suite {report['suite_version']} ({report['seeds']} episodes per entry)"
    return f"{head}, {report['date']}; {packages}"


def _cells(report: dict[str, Any], scenario: str, mean_fmt: str, ci_fmt: str, missing: str) -> list[str]:
    """Return each entry's "mean [low, high]" of one scenario (``missing`` where it has none)."""
    cells = []
    for e in report["entries"]:
        s = e["scenarios"].get(scenario)
        if s is None:
            cells.append(missing)
            continue
        low, high = s["ci95"]
        cells.append(f"{s['mean_abs_final_heading_error_deg']:{mean_fmt}} [{low:{ci_fmt}}, {high:{ci_fmt}}]")
    return cells


def to_table(report: dict[str, Any]) -> str:
    """Return the ranked table for stdout."""
    lines = [_header(report), ""]
    entries = report["entries"]
    # columns as wide as the longest name: a trained entry's name ("residual_kinematic3d:model")
    # ran into its neighbours at fixed widths
    wide = max([22, *(len(e["entry"]) for e in entries)])
    lines.append(f"{'rank':>4}  {'entry':<{wide}} {'mean |final| deg':>16} {'RMS deg':>8} {'complete':>9}")
    for e in entries:
        flag = "" if e["complete_suite"] else "  (partial)"
        lines.append(
            f"{e['rank']:>4}  {e['entry']:<{wide}} {e['score_deg']:16.3f} {e['rms_heading_error_deg']:8.3f} "
            f"{100 * e['completion']:8.0f}%{flag}"
        )
    if entries:
        names = list(entries[0]["scenarios"])
        first = max([18, *(len(n) + 2 for n in names)])
        widths = [max(26, len(e["entry"]) + 2) for e in entries]
        lines.append("")
        lines.append("mean |final heading error| (deg) [95 % bootstrap CI] per scenario")
        lines.append(
            f"{'scenario':<{first}}"
            + "".join(f"{e['entry']:>{w}}" for e, w in zip(entries, widths, strict=True))
        )
        for name in names:
            cells = _cells(report, name, "7.2f", "5.2f", "-")
            lines.append(
                f"{name:<{first}}" + "".join(f"{c:>{w}}" for c, w in zip(cells, widths, strict=True))
            )
        for e in entries:
            for name, s in e["scenarios"].items():
                for f in s["failures"]:
                    lines.append(f"  {e['entry']} {name} seed {f['seed']}: {f['reason']}")
    return "\n".join(lines)


def to_markdown(report: dict[str, Any]) -> str:
    """Return the leaderboard as Markdown (the README's leaderboard section)."""
    out = [f"_{_header(report)}_", ""]
    out.append(
        "| rank | entry | mean \\|final heading error\\| (deg) | RMS heading error (deg) | completion |"
    )
    out.append("|---:|---|---:|---:|---:|")
    for e in report["entries"]:
        out.append(
            f"| {e['rank']} | {e['entry']} | {e['score_deg']:.3f} | {e['rms_heading_error_deg']:.3f} "
            f"| {100 * e['completion']:.0f} % |"
        )
    if report["entries"]:
        names = list(report["entries"][0]["scenarios"])
        out += ["", "| scenario | env id | " + " | ".join(e["entry"] for e in report["entries"]) + " |"]
        out.append("|---|---|" + "---:|" * len(report["entries"]))
        for name in names:
            cells = _cells(report, name, ".2f", ".2f", "–")
            env_id = report["entries"][0]["scenarios"][name]["env_id"]
            out.append(f"| {name} | {env_id} | " + " | ".join(cells) + " |")
        out += [
            "",
            "Cells: mean |final heading error| in degrees over the scenario's seeds, "
            "[95 % bootstrap CI]. Rank: mean over scenarios, ties broken by RMS heading error.",
        ]
    return "\n".join(out) + "\n"


def to_json(report: dict[str, Any]) -> str:
    """Return the report as JSON."""
    return json.dumps(report, indent=2, default=str)


def plot(report: dict[str, Any], directory: str) -> list[str]:
    """Write per-scenario bar charts with CIs and the best entries' heading traces as PNGs."""
    from zoe_env._plotting import pyplot, save

    plt = pyplot()

    os.makedirs(directory, exist_ok=True)
    written = []
    entries = report["entries"]
    if not entries:
        return written
    names = list(entries[0]["scenarios"])
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(names)), 4))
    width = 0.8 / len(entries)
    for k, e in enumerate(entries):
        means = [
            e["scenarios"][n]["mean_abs_final_heading_error_deg"] if n in e["scenarios"] else 0 for n in names
        ]
        lows = [
            m - e["scenarios"][n]["ci95"][0] if n in e["scenarios"] else 0
            for m, n in zip(means, names, strict=True)
        ]
        highs = [
            e["scenarios"][n]["ci95"][1] - m if n in e["scenarios"] else 0
            for m, n in zip(means, names, strict=True)
        ]
        xs = np.arange(len(names)) + k * width
        ax.bar(xs, means, width, yerr=[lows, highs], capsize=2, label=e["entry"])
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2)
    ax.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("mean |final heading error| (deg)")
    ax.set_title(f"{report['suite_version']}")
    ax.legend(fontsize=8)
    written.append(save(fig, os.path.join(directory, "leaderboard_scenarios.png"), dpi=110))
    for name in names:
        fig, ax = plt.subplots(figsize=(6, 3))
        for e in entries[:3]:
            s = e["scenarios"].get(name)
            if not s:
                continue
            seed, trace = next(iter(s["traces"].items()))
            ax.plot(np.arange(len(trace)), trace, label=f"{e['entry']} (seed {seed})")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("heading error (deg)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        written.append(save(fig, os.path.join(directory, f"trace_{name}.png"), dpi=100))
    return written
