"""Documents generated from the code stay in step with it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from zoe_env.docs import observation_markdown

pytestmark = pytest.mark.core  # no MuJoCo, no SB3: make test-core

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_observation_document_is_the_generated_one():
    assert (DOCS / "observation.md").read_text() == observation_markdown(), (
        "run: python -m zoe_env.docs > docs/observation.md"
    )


def _readme_block(text: str) -> str:
    from zoe_env.leaderboard.report import README_BEGIN, README_END

    return text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip()


def test_the_readme_table_and_the_leaderboard_page_are_the_shipped_reports():
    import json

    from zoe_env.leaderboard.report import to_markdown

    report = json.loads((DOCS / "leaderboard.json").read_text())
    assert report["version"].startswith("heading-v1")
    readme = (DOCS.parent / "README.md").read_text()
    assert _readme_block(readme) == to_markdown(report, ["feedforward"], detail=False).strip(), (
        "run: zoe leaderboard --readme README.md --json docs/leaderboard.json --markdown docs/leaderboard.md"
    )
    assert (DOCS / "leaderboard.md").read_text() == to_markdown(report)


def test_the_readme_block_is_rewritten_in_place_and_a_missing_marker_is_named(tmp_path):
    import json

    from zoe_env.leaderboard.report import README_BEGIN, README_END, write_readme_table

    report = json.loads((DOCS / "leaderboard.json").read_text())
    page = tmp_path / "README.md"
    page.write_text(f"# title\n\n{README_BEGIN}\nstale table\n{README_END}\n\nafter\n")
    write_readme_table(report, page)
    once = page.read_text()
    assert "stale table" not in once and once.startswith("# title\n") and once.endswith("\nafter\n")
    assert "| rank | entry |" in _readme_block(once) and "path_following" not in _readme_block(once)
    write_readme_table(report, page)
    assert page.read_text() == once
    page.write_text("# no markers\n")
    with pytest.raises(ValueError, match="generated block"):
        write_readme_table(report, page)


AGENTS = DOCS.parent / "agents"


def test_the_agents_tuning_report_and_readme_tables_are_the_shipped_seed_spread_report():
    import json
    import re

    from agents.evaluate_agents import _diff, _markdown

    report = json.loads((AGENTS / "tuning-report.json").read_text())
    rerun = "run: python agents/evaluate_agents.py ... as in agents/README.md"
    assert (AGENTS / "tuning-report.md").read_text() == _markdown(report) + "\n", rerun
    rows = [line for line in (AGENTS / "README.md").read_text().splitlines() if line.startswith("|")]

    def row_of(pattern: str, what: str) -> str:
        found = [r for r in rows if re.search(pattern, r)]
        assert len(found) == 1, f"agents/README.md: one table row for {what}, found {len(found)}"
        return found[0]

    def minus(text: str) -> str:
        return text.replace("-", "\u2212")  # the README's figures use the minus sign

    checked = 0
    for g in report["groups"].values():  # a seed's row: its run first, its score, its paired difference
        for run, score in g["per_seed"].items():
            row = row_of(rf"^\| {re.escape(run)}[ |]", run)
            assert f"| {score:.1f} |" in row and minus(_diff(g["paired_with_base"][run])) in row, row
            checked += 1
    seen = set()
    for a in report["ablations"].values():  # an ablation's row: the run in backticks, once
        for run, r in a["runs"].items():
            if run in seen:
                continue  # a run ablated against two references is paired in its row with the first
            seen.add(run)
            row = row_of(rf"\| `{re.escape(run)}` \|", run)
            assert f"| {r['score']:.1f} |" in row and minus(_diff(r["vs_ref"])) in row, row
            checked += 1
    for name, e in report.get("parts", {}).items():
        row = row_of(rf"\| `{re.escape(name)}` \|", name)
        assert minus(_diff({"diff": e["mean"], "ci95": e["ci95"]})) in row, row
        checked += 1
    assert checked >= 6


def test_the_published_scoring_stamp_is_the_one_the_code_prints():
    import json
    import re

    from zoe_env.leaderboard.report import scoring_hash
    from zoe_env.leaderboard.suite import load_suite

    report = json.loads((DOCS / "leaderboard.json").read_text())
    stamp = scoring_hash(load_suite(report["suite"]))
    assert report["scoring_hash"] == stamp, "the published report was made by other scoring code: rerun it"
    for name in ("README.md", "docs/leaderboard.md", "docs/leaderboard.html"):
        text = (DOCS.parent / name).read_text()
        found = set(re.findall(r"scoring (?:<code>)?([0-9a-f]{12})", text))
        assert found == {stamp}, (name, found)


def test_the_stamp_moves_with_what_computes_scores_and_not_with_formatting():
    from zoe_env.leaderboard import report

    source = Path(report.__file__).read_text()
    base = report.computing_code(source)
    assert "to_table" not in base and "entry_track" in base and "_audit" in base
    # a renderer reworded, a docstring and a comment changed: the same code
    reworded = source.replace('"fresh-seed audit, ', '"the fresh-seed audit, ').replace(
        '"""Return one entry\'s measurements', '"""Return, reworded, one entry\'s measurements'
    )
    assert reworded != source and report.computing_code(reworded) == base
    # a change to what counts as a missing episode: other code
    changed = source.replace('scored.failure == "missing"', 'scored.failure == "absent"')
    assert changed != source and report.computing_code(changed) != base


def test_the_trust_models_power_table_is_the_simulations():
    import json
    import sys

    sys.path.insert(0, str(DOCS.parent))
    from benchmarks.audit_power import markdown

    table = json.loads((DOCS.parent / "benchmarks" / "audit_power.json").read_text())
    text = (DOCS / "trust-model.md").read_text()
    shown = text.split("<!-- audit power: generated -->\n", 1)[1].split(
        "\n<!-- end of the audit power table -->"
    )[0]
    assert shown == markdown(table), (
        "run: python benchmarks/audit_power.py simulate --audits 1000 --fresh 1 2 3"
    )


ROOT = DOCS.parent
# a path into one of the repository's folders, as code and documents name them
_PATH = re.compile(
    r"(?<![\w/.-])((?:\.\./)*(?:docs|agents|benchmarks|baselines|assets|tests|zoe_env)/[\w./-]*\w)"
)
_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
_SKIPPED = {".venv", "runs", ".git", "build", "dist", "node_modules"}
# records of their day: they name files since removed or renamed (their links must still resolve)
_HISTORY = ("CHANGELOG.md", "docs/history/", "docs/experiments/")


def _sources() -> list[Path]:
    out = []
    for path in sorted(ROOT.rglob("*")):
        parts = path.relative_to(ROOT).parts
        if path.suffix in {".py", ".md", ".toml", ".yml"} and not any(
            p in _SKIPPED or p.startswith(".") or p.endswith(".egg-info") for p in parts
        ):
            out.append(path)
    return out


def _wheel_paths() -> dict[str, str]:
    """Return the wheel's folders as the repository holds them (pyproject's force-include, reversed)."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    included = data["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
    return {inside: source for source, inside in included.items()}


def _resolves(ref: str, where: Path, wheel: dict[str, str]) -> bool:
    if ref.startswith("../"):
        return (where.parent / ref).exists()
    for inside, source in wheel.items():
        if ref == inside or ref.startswith(inside + "/"):
            ref = source + ref[len(inside) :]
    return (ROOT / ref).exists()


def test_every_path_and_link_in_code_and_docs_is_in_the_repository():
    wheel = _wheel_paths()
    missing = []
    sources = _sources()
    for path in sources:
        name = str(path.relative_to(ROOT))
        text = path.read_text(encoding="utf-8")
        if not name.startswith(_HISTORY):
            for m in _PATH.finditer(text):
                if not _resolves(m.group(1), path, wheel):
                    missing.append(f"{name}: {m.group(1)}")
        if path.suffix == ".md":
            for m in _LINK.finditer(text):
                ref = m.group(1)
                if not re.match(r"^[a-z]+:", ref) and not (path.parent / ref).exists():
                    missing.append(f"{name}: link {ref}")
    assert len(sources) > 100 and any(s.name == "controller.md" for s in sources)
    assert missing == []


def test_the_reference_checker_names_a_missing_path_and_a_broken_link(tmp_path):
    page = tmp_path / "page.md"
    nowhere = "docs" + "/nowhere.md"  # spelt apart so that this file names no missing path itself
    page.write_text(f"see `{nowhere}` and [the spec](controller.md) and [x](gone.md)")
    found = [m.group(1) for m in _PATH.finditer(page.read_text())]
    assert found == [nowhere] and not _resolves(found[0], page, _wheel_paths())
    assert _resolves("docs/controller.md", page, {}) and _resolves(
        "zoe_env/baselines/kinematic_3d.py", page, _wheel_paths()
    )
    links = [m.group(1) for m in _LINK.finditer(page.read_text())]
    assert links == ["controller.md", "gone.md"]


def test_the_baselines_readme_names_every_shipped_entry_and_the_current_flags():
    from zoe_env.leaderboard.entries import ALL

    page = (ROOT / "baselines" / "README.md").read_text(encoding="utf-8")
    files = {p.stem for p in (ROOT / "baselines").glob("*.py")} - {"tune"}
    assert files == set(ALL)  # every file is an entry, every entry a file
    for name in files:
        assert f"`{name}.py`" in page, name
    assert "--scenario" not in page and "--stratum" in page


def _markdown_header(markdown: str, track: str) -> list[str]:
    lines = markdown.splitlines()
    header = lines[lines.index(f"**{track}**") + 2]
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", header)[1:-1]]


def test_every_format_shows_the_ranked_table_s_columns_and_a_new_column_is_one_line(monkeypatch):
    import json
    from html.parser import HTMLParser

    from zoe_env.leaderboard import report as rep
    from zoe_env.leaderboard.html import to_html

    class Heads(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.table, self.cell, self.heads, self.rows = "", None, {}, {}

        def handle_starttag(self, tag, attrs):
            if tag == "table":
                self.table = dict(attrs).get("id", "")
            elif tag in ("th", "td"):
                self.cell = tag

        def handle_data(self, data):
            if self.cell == "th":
                self.heads.setdefault(self.table, []).append(data)
            elif self.cell == "td":
                self.rows.setdefault(self.table, []).append(data)
            self.cell = None

    report = json.loads((DOCS / "leaderboard.json").read_text())
    extra = rep.Column("a new column", "completion", ".3f")
    for columns in (rep.RANK_COLUMNS, (*rep.RANK_COLUMNS, extra)):
        monkeypatch.setattr(rep, "RANK_COLUMNS", columns)
        titles = [c.title for c in columns]
        parser = Heads()
        parser.feed(to_html(report, images={}))
        text = rep.to_table(report).splitlines()
        for track, t in report["tracks"].items():
            assert _markdown_header(rep.to_markdown(report), track) == titles  # docs/leaderboard.md
            assert parser.heads[f"rank-{track}"] == titles  # the HTML page
            header = text[text.index(f"== {track} ==") + 1]
            assert re.split(r"\s{2,}", header.strip()) == titles  # the terminal's
            # each entry's row: one cell per column, its value as the column formats it
            cells = parser.rows[f"rank-{track}"][: len(titles) * len(t["entries"])]
            for k, e in enumerate(t["entries"]):
                row = cells[k * len(titles) : (k + 1) * len(titles)]
                assert row == [rep.cell(c, e) for c in columns]
        assert (
            _markdown_header(rep.to_markdown(report, ["feedforward"], detail=False), "feedforward") == titles
        )
    assert (
        titles[-1] == "a new column"
        and rep.cell(extra, report["tracks"]["feedforward"]["entries"][0]) == "1.000"
    )
