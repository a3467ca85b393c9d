"""The leaderboard's web page in a real browser: headless Chromium renders it; its tables are the report's."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from zoe_env.leaderboard import report as rep
from zoe_env.leaderboard.entries import baselines_dir
from zoe_env.leaderboard.html import write_html
from zoe_env.leaderboard.runner import evaluate, plan
from zoe_env.leaderboard.sandbox import probe
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import parse_submission
from zoe_env.leaderboard.suite import load_suite

TINY = str(Path(__file__).parent / "data" / "tiny-suite.toml")
# the flags a probe of this workplace used: no network, no first-run, no background services
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    assert found, "headless Chromium is missing: the README's test command installs Debian's chromium"
    return found


def _render(profile: Path, page: Path, *flags: str) -> str:
    """Run headless Chromium on ``page`` with ``flags`` (its own profile folder); return its stdout."""
    return subprocess.run(
        [_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *flags, page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout


class _Tables(HTMLParser):
    """Collect every table with an id: its rows, each a list of (text, data-value) cells."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[tuple[str, str | None]]]] = {}
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._value: str | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and a.get("id"):
            self._table = a["id"]
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append([])
        elif tag == "td" and self._table:
            self._cell, self._value = [], a.get("data-value")

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def handle_endtag(self, tag):
        if tag == "td" and self._table and self._cell is not None:
            self.tables[self._table][-1].append(("".join(self._cell).strip(), self._value))
            self._cell = None
        elif tag == "table":
            self._table = None


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    folder = tmp_path_factory.mktemp("html")
    suite = load_suite(TINY)
    subs = [
        parse_submission(str(baselines_dir() / f"{n}.py"))
        for n in ("kinematic_2d", "kinematic_3d", "pure_pursuit")
    ]
    store = Store(folder / "lb.db")
    evaluate(plan(subs, suite, store), store, workers=2)
    report = rep.build_report(suite, store.rows(suite.version), subs, sandbox=probe())
    store.close()
    path = write_html(report, folder / "board.html")
    return report, path


def test_the_rendered_tables_are_the_reports(page, tmp_path):
    report, path = page
    assert "http" not in path.read_text().replace("http-equiv", "")  # nothing to fetch: self-contained
    dom = _render(tmp_path / "profile", path, "--dump-dom")
    parser = _Tables()
    parser.feed(dom)
    for track, t in report["tracks"].items():
        rows = [r for r in parser.tables[f"rank-{track}"] if r]
        assert [r[1][0] for r in rows] == [e["entry"] for e in t["entries"]]  # the same entries, in order
        for row, entry in zip(rows, t["entries"], strict=True):
            assert int(row[0][1]) == entry["rank_group"]
            assert float(row[2][1]) == entry["score"]  # the very number, not a rounding of it
            assert json.loads(row[3][1]) == entry["score_ci95"]
        strata = [r for r in parser.tables[f"strata-{track}"] if r]
        assert [r[0][0] for r in strata] == list(t["entries"][0]["strata"])
        for row in strata:
            for cell, entry in zip(row[1:], t["entries"], strict=True):
                assert float(cell[1]) == entry["strata"][row[0][0]]["score"]
        pairs = [r for r in parser.tables[f"pairs-{track}"] if r]
        for p in t["pairs"]:
            i = [e["entry"] for e in t["entries"]].index(p["a"])
            j = [e["entry"] for e in t["entries"]].index(p["b"])
            assert float(pairs[i][j + 1][1]) == p["diff"] and float(pairs[j][i + 1][1]) == -p["diff"]


def test_a_screenshot_of_the_page_is_not_blank(page, tmp_path):
    _, path = page
    shot = tmp_path / "board.png"
    _render(tmp_path / "profile", path, f"--screenshot={shot}", "--window-size=1200,1600")
    from matplotlib import image

    pixels = image.imread(str(shot))
    assert pixels.shape[0] >= 1000 and pixels.shape[1] >= 1000
    assert float(np.std(pixels[..., :3])) > 0.05  # text, tables and plots, not one colour
    assert (pixels[..., :3].mean(axis=2) < 0.5).mean() > 0.01  # some of it is dark: the text


# measured in the page itself once it is laid out, and written into it for --dump-dom to read
_LAYOUT_PROBE = """<script>
window.addEventListener("load", () => {
  const width = document.documentElement.clientWidth;
  const boxes = [...document.querySelectorAll("table, img")].map((el) => {
    const r = el.getBoundingClientRect();
    return {id: el.id || el.alt || el.tagName, left: r.left, right: r.right, w: r.width, h: r.height};
  });
  const top = window.parent.document;  // the page itself, or the frame that holds it at a phone's width
  const out = top.createElement("pre");
  out.id = "layout-probe";
  out.textContent = JSON.stringify({width, scroll: document.documentElement.scrollWidth, boxes});
  top.body.appendChild(out);
});
</script>"""
# headless Chromium's window is at least 500 px wide: a phone's width is a frame of the page
_FRAME = (
    '<!DOCTYPE html><html><body style="margin:0"><iframe style="width:{width}px;height:900px;border:0" '
    'srcdoc="{page}"></iframe></body></html>'
)


@pytest.mark.parametrize("width", [1280, 375])  # a desktop, and a phone's CSS width
def test_the_page_fits_a_desktop_and_a_phone_without_sideways_scrolling(page, tmp_path, width):
    _, path = page
    import html as _html
    import re

    probed = tmp_path / "probed.html"
    text = path.read_text().replace("</body>", _LAYOUT_PROBE + "</body>")
    if width < 500:
        text = _FRAME.format(width=width, page=_html.escape(text, quote=True))
    probed.write_text(text)
    flags = (f"--window-size={width},900", "--virtual-time-budget=5000", "--dump-dom")
    dom = _render(tmp_path / "profile", probed, *flags)
    found = re.search(r'<pre id="layout-probe">(.*?)</pre>', dom, re.S)
    assert found, "the layout probe did not run"
    layout = json.loads(_html.unescape(found.group(1)))
    assert layout["width"] <= width
    assert layout["scroll"] <= layout["width"], layout["scroll"]  # no sideways scrolling of the page
    tables = [b for b in layout["boxes"] if b["id"].startswith(("rank-", "strata-", "pairs-"))]
    assert tables and len(layout["boxes"]) >= len(tables)
    for box in layout["boxes"]:  # every table and chart is on the page, inside its width
        assert box["w"] > 0 and box["h"] > 0, box
        assert box["left"] >= 0 and box["right"] <= layout["width"] + 0.5, box
    shot = tmp_path / f"board-{width}.png"
    _render(tmp_path / "profile2", probed, f"--screenshot={shot}", f"--window-size={max(width, 500)},900")
    from matplotlib import image

    pixels = image.imread(str(shot))[:, :width, :3]  # the page's own width
    assert float(np.std(pixels)) > 0.05 and (pixels.mean(axis=2) < 0.5).mean() > 0.005  # text, drawn
