"""OUT/report.html: one self-contained page that parses and inlines every figure."""

import base64
import io
from html.parser import HTMLParser

import matplotlib
import pytest
from PIL import Image

from navsim.figures.html import REPORT_NAME, write_html_report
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
    """Collects images, links, tables and text, and checks that every element is closed."""

    def __init__(self):
        super().__init__()
        self.stack, self.images, self.external, self.rows, self.figures = [], [], [], 0, []
        self.text, self.tables = [], []  # rows per <table>, in page order

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag not in VOID:
            self.stack.append(tag)
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        if tag == "figure":
            self.figures.append(attrs.get("id"))
        if tag == "table":
            self.tables.append(0)
        if tag == "tr":
            self.rows += 1
            self.tables[-1] += 1
        for key in ("src", "href"):
            if key in attrs and not attrs[key].startswith("data:"):
                self.external.append(attrs[key])
        if tag in ("script", "link", "iframe"):
            self.external.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    (root / "report-test.toml").write_text(SCENARIO)
    out = root / "out"
    assert run_sweep(load_scenario(root / "report-test.toml"), out, jobs=1, progress=False).ran == 8
    path = write_html_report(out)
    page = Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return out, path, page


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
    assert page.tables[1] == len(summary) + 1  # why missions ended: one row per (agent, N)
    assert [len(part) + 1 for _, part in tables] == page.tables[2:]  # header + one per N
    assert {part["metric"].iloc[0] for _, part in tables} >= {"safe_mission", "unsafe"}
    for _, part in tables:
        assert f"{part['metric'].iloc[0]}: against oracle" in text
    rates = table[table["metric"] == "safe_mission"]
    for _, row in rates.iterrows():
        assert f"{row['diff']:+.2f} [{row['diff_lo']:+.2f}, {row['diff_hi']:+.2f}]" in text
