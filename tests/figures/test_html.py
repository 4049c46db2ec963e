"""OUT/report.html: one self-contained page that parses, inlines every figure and reads well.

Laid out for reading: the figures first, then the summary, the causes and, collapsed, the
paired comparisons; every table in its own sideways-scrolling box; a table of contents whose
links all resolve. The browser's view of the same page: ``test_report_browser.py``.
"""

import base64
import dataclasses
import io
import re
from html.parser import HTMLParser

import matplotlib
import pytest
from PIL import Image

from navsim.figures.html import (
    REPORT_NAME,
    SECTION_IDS,
    TABLE_BOX,
    build_html_report,
    write_html_report,
)
from navsim.figures.sweep import FIGURE_NAMES
from navsim.study.compare import families, sweep_data_comparisons
from navsim.study.results import read_sweep
from navsim.study.scenario import load_scenario
from navsim.study.sweep import run_sweep

matplotlib.use("Agg")

SCENARIO = """
name = "report-test"
description = "report test <two agents> & two N"
[sweep]
objects = [15, 30]
seeds = 2
[agents]
oracle = "oracle"
binary-t025 = "binary-t025"
[scoring]
time_limit_s = 40.0
"""

VOID = {"meta", "img", "br", "hr", "link", "input", "source", "col", "area", "base", "wbr"}


class Page(HTMLParser):
    """Collects images, links, tables and text, and checks that every element is closed.

    ``order`` lists the page's landmarks in document order: ``("img", src)``, ``("table", i)``
    and ``("section", id)``. Per table (in page order) ``tables`` counts its rows, ``body_rows``
    those of its ``<tbody>`` and ``ancestors`` holds the (tag, attributes) of every element
    around it, innermost last.
    """

    def __init__(self):
        super().__init__()
        self.stack, self.images, self.external, self.rows, self.figures = [], [], [], 0, []
        self.text, self.tables = [], []  # rows per <table>, in page order
        self.body_rows, self.ancestors, self.order = [], [], []
        self.ids, self.links, self.toc_links, self.style = [], [], [], []

    def _inside(self, tag):
        return any(t == tag for t, _ in self.stack)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "id" in attrs:
            self.ids.append(attrs["id"])
        if tag == "img":
            self.images.append(attrs.get("src", ""))
            self.order.append(("img", attrs.get("src", "")))
        if tag == "figure":
            self.figures.append(attrs.get("id"))
        if tag == "section":
            self.order.append(("section", attrs.get("id")))
        if tag == "table":
            self.order.append(("table", len(self.tables)))
            self.tables.append(0)
            self.body_rows.append(0)
            self.ancestors.append(list(self.stack))
        if tag == "tr":
            self.rows += 1
            self.tables[-1] += 1
            self.body_rows[-1] += self._inside("tbody")
        if tag == "a" and "href" in attrs:
            self.links.append(attrs["href"])
            if self._inside("nav"):
                self.toc_links.append(attrs["href"])
        for key in ("src", "href"):
            if key in attrs and not attrs[key].startswith(("data:", "#")):
                self.external.append(attrs[key])
        if tag in ("script", "link", "iframe"):
            self.external.append(tag)
        if tag not in VOID:
            self.stack.append((tag, attrs))

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1][0] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)
        if self._inside("style"):
            self.style.append(data)

    def index(self, kind):
        """Where the first landmark of ``kind`` is in ``order`` (None: there is none)."""
        return next((i for i, (k, _) in enumerate(self.order) if k == kind), None)

    def section_of(self, table):
        """The id of the innermost <section> around table number ``table``."""
        ids = [a.get("id") for t, a in self.ancestors[table] if t == "section"]
        return ids[-1] if ids else None


def parse(text):
    page = Page()
    page.feed(text)
    page.close()
    return page


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    (root / "report-test.toml").write_text(SCENARIO)
    out = root / "out"
    assert run_sweep(load_scenario(root / "report-test.toml"), out, jobs=1, progress=False).ran == 8
    path = write_html_report(out)
    return out, path, parse(path.read_text(encoding="utf-8"))


def test_the_report_is_one_well_formed_page(report):
    out, path, page = report
    assert path == out / REPORT_NAME
    assert path.read_text().startswith("<!DOCTYPE html>")
    assert page.stack == []
    assert page.external == []


def test_every_figure_is_inlined_as_a_png(report):
    _, _, page = report
    assert page.figures == list(FIGURE_NAMES)
    assert len(page.images) == len(FIGURE_NAMES)
    for src in page.images:
        prefix = "data:image/png;base64,"
        assert src.startswith(prefix)
        with Image.open(io.BytesIO(base64.b64decode(src[len(prefix) :]))) as image:
            image.load()
            assert image.format == "PNG" and image.width > 300
            assert any(lo != hi for lo, hi in image.convert("RGB").getextrema())


def test_the_report_holds_the_scenario_and_the_summary(report):
    out, _, page = report
    text = "".join(page.text)
    assert "report test <two agents> & two N" in text  # escaped in the page, intact as text
    assert "time_limit_s = 40.0" in text and "[agents]" in text
    summary = read_sweep(out).summary
    assert page.tables[0] == len(summary) + 1  # header row + one per (agent, N)
    assert page.body_rows[0] == len(summary)
    assert "SCT" in text and "SPL" in text
    assert "binary-t025" in text and "4 finished, 0 failed" not in text
    assert "8 finished, 0 failed" in text


def test_the_report_of_a_folder_without_a_store_fails(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_html_report(tmp_path)


def test_the_report_holds_the_paired_comparisons_against_the_baseline(report):
    out, _, page = report
    text = "".join(page.text)
    table = sweep_data_comparisons(read_sweep(out))
    assert set(table["family"]) == {"against oracle"}  # baseline: the oracle, by default
    tables = families(table)
    summary = read_sweep(out).summary
    assert page.body_rows[1] == len(summary)  # why missions ended: one row per (agent, N)
    assert page.tables[1] == len(summary) + 2  # under two header rows (cause kind, cause)
    assert [len(part) + 1 for _, part in tables] == page.tables[2:]  # header + one per N
    assert {part["metric"].iloc[0] for _, part in tables} >= {"safe_mission", "unsafe"}
    for _, part in tables:
        assert f"{part['metric'].iloc[0]}: against oracle" in text
    rates = table[table["metric"] == "safe_mission"]
    for _, row in rates.iterrows():
        assert f"{row['diff']:+.2f} [{row['diff_lo']:+.2f}, {row['diff_hi']:+.2f}]" in text


def test_the_figures_come_before_every_table(report):
    _, _, page = report
    assert page.index("img") is not None and page.index("table") is not None
    assert page.index("img") < page.index("table")
    # the figures are the first section, and it holds nothing but them
    sections = [name for kind, name in page.order if kind == "section"]
    assert sections == ["figures", "summary", "causes", "comparisons", "run", "scenario"]
    assert sections == [name for name in SECTION_IDS if name != "failed"]  # the contents' order
    first_section = page.order.index(("section", "figures"))
    assert all(kind == "img" for kind, _ in page.order[first_section + 1 : page.index("table") - 1])


def test_the_comparison_tables_are_collapsed_and_the_others_open(report):
    _, _, page = report
    assert len(page.tables) > 2
    for table in range(len(page.tables)):
        details = [a for t, a in page.ancestors[table] if t == "details"]
        if page.section_of(table) == "comparisons":
            assert len(details) == 1 and "open" not in details[0], f"table {table} is not collapsed"
        else:
            assert page.section_of(table) in ("summary", "causes") and not details


def test_the_collapsed_comparisons_say_what_they_hold(report):
    out, path, _ = report
    page = path.read_text(encoding="utf-8")
    table = sweep_data_comparisons(read_sweep(out))
    summaries = re.findall(r"<summary>(.*?)</summary>", page, flags=re.S)
    assert len(summaries) == len(families(table))
    for text, (family, part) in zip(summaries, families(table), strict=True):
        metric = part["metric"].iloc[0]
        assert text.startswith(f"{metric}: {family} ") and f"({len(part)} rows, " in text


def test_every_link_of_the_contents_resolves(report):
    _, _, page = report
    assert len(page.ids) == len(set(page.ids))  # ids are unique
    assert page.toc_links, "no table of contents"
    assert {link.removeprefix("#") for link in page.toc_links} == {
        *(name for name in SECTION_IDS if name != "failed"),
        *page.figures,
    }
    for link in page.links:
        assert link.startswith("#") and link[1:] in page.ids, link


def test_every_table_scrolls_in_its_own_box(report):
    _, _, page = report
    for table, ancestors in enumerate(page.ancestors):
        tag, attrs = ancestors[-1]
        assert tag == "div" and TABLE_BOX in attrs.get("class", "").split(), f"table {table}"
    style = re.sub(r"\s+", " ", "".join(page.style))
    box = re.search(rf"div\.{TABLE_BOX} {{([^}}]*)}}", style)
    assert box, "no style for the table boxes"
    rules = dict(r.strip().split(": ", 1) for r in box.group(1).split(";") if r.strip())
    assert rules.get("overflow-x") == "auto" and rules.get("max-width") == "100%"
    # figures shrink to the page's width, the scenario's text scrolls in its own box too
    assert re.search(r"figure img {[^}]*max-width: 100%", style)
    assert re.search(r"pre {[^}]*overflow-x: auto", style)


def test_the_plane_caption_names_the_n_it_shows(report):
    _, _, page = report
    text = "".join(page.text)
    # the sweep flew N = 15 and 30; the plane's default range is 30..90
    assert "Safety/efficiency plane over N = 30:" in text
    assert "30..90" not in text


def test_failed_episodes_are_announced_at_the_top_and_linked(report):
    out, _, _ = report
    data = read_sweep(out)
    episodes = data.episodes.copy()
    episodes.loc[episodes.index[0], ["status", "error"]] = ["error", "Traceback\nValueError: boom"]
    page_text = build_html_report(
        out,
        data=dataclasses.replace(data, episodes=episodes),
        comparisons=sweep_data_comparisons(data),
    )
    page = parse(page_text)
    assert "#failed" in page.toc_links and "failed" in page.ids
    sections = [name for kind, name in page.order if kind == "section"]
    assert sections.index("failed") == sections.index("comparisons") + 1
    warning = page_text.index('class="warning"')
    assert warning < page_text.index('<section id="figures"')
    assert "1 episode failed" in page_text and "ValueError: boom" in page_text
    assert "7 finished, 1 failed" in "".join(page.text)
    for link in page.links:
        assert link[1:] in page.ids, link
