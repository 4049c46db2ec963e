"""report.html in a real headless Chromium: the figures start in the first screen, and no
table makes the page wider than a 1,400 px window.

Two views of the same page, both from the browser itself (``benchmarks/report_screenshot.py``):

- its layout, measured by a script appended to a copy of the page (the report holds none) and
  read back with ``--dump-dom``: where the first figure and the first open table start, and the
  page's scroll width, closed and with every ``<details>`` open. A page wider than the window is
  one the reader must scroll sideways; a screenshot cannot show that (it is cut at the window's
  width), the measured width can. At 800 px the page must still fit, its widest table
  scrolling inside its own box instead.
- a screenshot of the first 1,400 x 900 pixels: where the layout puts the first figure, the
  screenshot's pixels must be the figure's own (its PNG, from the page, scaled to the size it
  is shown at), over at least ``FIGURE_ROWS`` rows. A shift of two pixels already drops the
  correlation from 1.0 to about 0.5; the layout before the report was laid out for reading
  (every table above the figures: the first figure 1,800 px down here, 12,300 px in the
  reference sensing study) shows none of it, and was 1,420 px wide here.

Skipped where no Chromium is on PATH (``apt-get install chromium``; ``.ci/run`` installs it).
"""

import importlib.util
import sys
from pathlib import Path

import pytest

from navsim.figures.html import write_html_report
from navsim.study.scenario import load_scenario
from navsim.study.sweep import run_sweep

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "report_screenshot.py"

SCENARIO = """
name = "browser-test"
description = "the report in a browser: two agents, two N, two seeds"
[sweep]
objects = [15, 30]
seeds = 2
[agents]
oracle = "oracle"
binary-t025 = "binary-t025"
[scoring]
time_limit_s = 40.0
"""

WIDTH, HEIGHT = 1400, 900
FIGURE_ROWS = 300
"""Pixel rows of the first figure the first screen must show (here and for the reference
studies: 722, the figure from 177 px down to the screen's bottom)."""
MATCH = 0.8
"""Least correlation of those rows with the figure's own pixels (found: 1.000)."""


def _browser_tools():
    spec = importlib.util.spec_from_file_location("report_screenshot", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


tools = _browser_tools()


@pytest.fixture(scope="module")
def browser():
    path = tools.find_chromium()
    if path is None:
        pytest.skip(
            f"no Chromium on PATH (looked for {', '.join(tools.BROWSERS)}): "
            "apt-get install chromium to check report.html in a browser"
        )
    return path


@pytest.fixture(scope="module")
def report(browser, tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    (root / "browser-test.toml").write_text(SCENARIO)
    out = root / "out"
    assert (
        run_sweep(load_scenario(root / "browser-test.toml"), out, jobs=1, progress=False).ran == 8
    )
    return write_html_report(out)


def test_a_figure_is_in_the_first_screen(browser, report, tmp_path):
    page = tools.layout(report, width=WIDTH, height=HEIGHT, browser=browser)
    assert page.first_image_top is not None and page.first_image_top < HEIGHT / 2
    assert page.first_table_top is not None and page.first_table_top > page.first_image_top
    png = tools.screenshot(
        report, tmp_path / "first.png", width=WIDTH, height=HEIGHT, browser=browser
    )
    rows, match = tools.first_figure_on_screen(report, png, page)
    assert rows >= FIGURE_ROWS, f"the first screen shows {rows} rows of the first figure"
    assert match >= MATCH, f"the first screen's pixels are not the figure's ({match:.3f})"


def test_the_page_fits_a_1400_px_window_and_tables_scroll_in_their_boxes(browser, report):
    page = tools.layout(report, width=WIDTH, height=HEIGHT, browser=browser)
    assert page.width == WIDTH
    assert page.scroll_width <= page.width and page.scroll_width_open <= page.width
    assert page.boxes and page.scrolling_boxes == 0  # this sweep's tables fit as they are
    narrow = tools.layout(report, width=800, height=HEIGHT, browser=browser)
    assert narrow.scroll_width <= narrow.width and narrow.scroll_width_open <= narrow.width
    assert narrow.scrolling_boxes >= 1  # the causes table: wider than 800 px, it scrolls inside
