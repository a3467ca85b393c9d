"""The leaderboard as one self-contained web page: no network needed to view it, plots embedded.

:func:`to_html` renders a report (:func:`zoe_env.leaderboard.report.build_report`) with its
figures inlined as PNG data; every number a reader compares carries a ``data-value`` attribute
with the JSON report's value, so a test can read the rendered page back against the report.
"""

from __future__ import annotations

import base64
import html
import tempfile
from pathlib import Path
from typing import Any

from zoe_env.leaderboard import report as reports
from zoe_env.leaderboard.report import QUICK_BANNER, Column, sandbox_line

__all__ = ["to_html", "write_html"]

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 2em; border-bottom: 1px solid #ccc; }
/* a wide table scrolls inside its own box: the page never scrolls sideways, even on a phone */
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; display: block; max-width: 100%;
  overflow-x: auto; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th:first-child, td:first-child, td.name { text-align: left; }
tr.group-1 td { background: #eef6ee; }
td.flagged { color: #b00; font-weight: bold; }
.meta { color: #555; font-size: 0.9em; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.banner { background: #fff3cd; border: 1px solid #e0b100; padding: 0.5em 0.8em; }
"""


def _num(value: Any, spec: str = ".1f") -> str:
    if value is None:
        return "<td>-</td>"
    return f'<td data-value="{value!r}">{format(value, spec)}</td>'


def _cell(column: Column, entry: dict[str, Any]) -> str:
    """Return ``entry``'s cell of ``column``; a number's carries the report's value as ``data-value``."""
    text = html.escape(reports.cell(column, entry))
    value = entry[column.key]
    if column.kind == "name":
        return f'<td class="name">{text}</td>'
    if column.kind == "ci":
        return f'<td data-value="[{value[0]!r}, {value[1]!r}]">{text}</td>'
    if column.kind == "number" and isinstance(value, int | float):
        return f'<td data-value="{value!r}">{text}</td>'
    return f"<td>{text}</td>"


def _track(track: str, t: dict[str, Any], audit: list[dict[str, Any]], images: dict[str, str]) -> list[str]:
    out = [f'<h2 id="track-{track}">{html.escape(track)}</h2>']
    out.append(
        f'<table id="rank-{track}"><thead><tr>'
        + "".join(f"<th>{html.escape(c.title)}</th>" for c in reports.RANK_COLUMNS)
        + "</tr></thead><tbody>"
    )
    for e in t["entries"]:
        tds = "".join(_cell(c, e) for c in reports.RANK_COLUMNS)
        out.append(f'<tr class="group-{e["rank_group"]}">{tds}</tr>')
    out.append("</tbody></table>")
    for name in t["partial"]:
        out.append(
            f"<p class='meta'>{html.escape(name)}: partial (not every episode stored), not ranked.</p>"
        )
    if t["min_detectable_difference"] is not None:
        out.append(
            "<p class='meta'>Score 0-100: the mean over strata of bounded per-episode scores (a failure "
            "scores 0). "
            "Rank: 1 + the number of entries significantly better (paired bootstrap at 95 %, "
            "Holm-corrected over "
            f"every pair); equal ranks are one group. Minimum detectable difference: "
            f"{t['min_detectable_difference']:.1f} points (80 % power), "
            f"{html.escape(reports.resolution_line(t))}.</p>"
        )
    entries = t["entries"]
    if entries:
        strata = list(entries[0]["strata"])
        out.append(
            f'<h3>Per stratum</h3><table id="strata-{track}"><thead><tr><th>stratum</th>'
            + "".join(f"<th>{html.escape(e['entry'])}</th>" for e in entries)
            + "</tr></thead><tbody>"
        )
        for s in strata:
            cells = []
            for e in entries:
                c = e["strata"][s]
                mark = " *" if c["deterministic"] else ""
                cells.append(
                    f'<td data-value="{c["score"]!r}">{c["score"]:.1f} [{c["ci95"][0]:.0f}, '
                    f"{c['ci95'][1]:.0f}]"
                    f" n={c['n']}{mark}</td>"
                )
            out.append(f"<tr><td>{html.escape(s)}</td>{''.join(cells)}</tr>")
        out.append(
            "</tbody></table><p class='meta'>score [95 % CI], n episodes; * every episode scored the same</p>"
        )
    if t["pairs"]:
        names = [e["entry"] for e in entries]
        pair = {(p["a"], p["b"]): p for p in t["pairs"]}
        out.append(
            f"<h3>Pairs: row minus column, points [95 % paired CI]</h3><table "
            f'id="pairs-{track}"><thead><tr><th></th>'
            + "".join(f"<th>{html.escape(n)}</th>" for n in names)
            + "</tr></thead><tbody>"
        )
        for a in names:
            row = [f"<td class='name'>{html.escape(a)}</td>"]
            for b in names:
                p = pair.get((a, b))
                sign = 1.0
                if p is None and (b, a) in pair:
                    p, sign = pair[(b, a)], -1.0
                if p is None:
                    row.append("<td>-</td>")
                    continue
                diff = sign * p["diff"]
                low, high = sorted((sign * p["ci95"][0], sign * p["ci95"][1]))
                star = " &#10003;" if p["significant"] else ""
                row.append(f'<td data-value="{diff!r}">{diff:+.1f} [{low:+.1f}, {high:+.1f}]{star}</td>')
            out.append(f"<tr>{''.join(row)}</tr>")
        out.append("</tbody></table><p class='meta'>&#10003;: significant after Holm's correction</p>")
    if audit:
        out.append(
            f'<h3>Fresh-seed audit</h3><table id="audit-{track}"><thead><tr><th>entry</th><th>fixed</th>'
            "<th>fresh</th><th>gap</th><th>tested on</th><th>p (mean, ranks)</th><th>flagged</th></tr>"
            "</thead><tbody>"
        )
        for a in audit:
            flag = "flagged" if a["flagged"] else "no"
            out.append(
                f"<tr><td class='name'>{html.escape(a['entry'])}</td>{_num(a['fixed'])}{_num(a['fresh'])}"
                f"{_num(a['gap'], '+.1f')}<td>{html.escape(a['reference'] or 'its own scores')}</td>"
                f"<td>{a['p_mean']:.3f}, {a['p_rank']:.3f}</td>"
                f"<td class='{'flagged' if a['flagged'] else ''}'>{flag}</td></tr>"
            )
        out.append("</tbody></table>")
    for name in (f"strata_{track}.png", f"profile_{track}.png"):
        if name in images:
            out.append(f'<img alt="{html.escape(name)}" src="data:image/png;base64,{images[name]}">')
    return out


def to_html(report: dict[str, Any], images: dict[str, str] | None = None) -> str:
    """Return the report as one HTML page; ``images`` maps a figure's file name to its PNG as base64."""
    images = images or {}
    versions = ", ".join(f"{k} {v}" for k, v in sorted(report["versions"].items()))
    box = report.get("sandbox") or {}
    body = [
        f"<h1>Zoë heading-error leaderboard: {html.escape(report['suite'])}</h1>",
        f"<p class='meta' id='meta'>suite version <code>{html.escape(report['version'])}</code>, scoring "
        f"<code>{html.escape(report['scoring_hash'])}</code>, {report['episodes_per_track']} episodes per "
        "track, each "
        f"against its reference run; run {html.escape(report['date'])}; {html.escape(versions)}</p>",
        f"<p class='meta' id='sandbox'>sandbox: Landlock {html.escape(sandbox_line(box))}</p>",
    ]
    if report.get("quick"):
        body.insert(1, f"<p class='banner' id='quick'><strong>Quick.</strong> This is a {QUICK_BANNER}.</p>")
    for track, t in report["tracks"].items():
        body += _track(track, t, report.get("audit", {}).get(track, []), images)
    if report["stress"]:
        body.append(
            "<h2>Stress list</h2><p class='meta'>no reference controller completes these; they are not "
            "scored</p>"
            "<table id='stress'><thead><tr><th>episode</th><th>completed by</th></tr></thead><tbody>"
        )
        for s in report["stress"]:
            done = ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in sorted(s["completed"].items())) or "-"
            body.append(
                f"<tr><td>{html.escape(s['stratum'])}/{html.escape(s['case'])} seed {s['seed']}</td>"
                f"<td>{html.escape(done)}</td></tr>"
            )
        body.append("</tbody></table>")
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>zoe_env leaderboard {html.escape(report['version'])}</title><style>{_STYLE}</style></head>"
        f"<body>{''.join(body)}</body></html>\n"
    )


def write_html(report: dict[str, Any], path: str | Path) -> Path:
    """Render the report's figures, embed them and write the page to ``path``."""
    from zoe_env.leaderboard.report import plot

    with tempfile.TemporaryDirectory() as folder:
        images = {Path(p).name: base64.b64encode(Path(p).read_bytes()).decode() for p in plot(report, folder)}
    target = Path(path)
    target.write_text(to_html(report, images), encoding="utf-8")
    return target
