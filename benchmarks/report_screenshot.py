"""report.html in a real headless browser: a screenshot of its first screen and its layout.

Run: python benchmarks/report_screenshot.py REPORT.html [REPORT.html ...] [--out-dir DIR]
     [--width 1400] [--height 900]

Needs a Chromium (``chromium``, ``chromium-browser`` or ``google-chrome`` on PATH; on Debian
``apt-get install chromium``). For each report it writes DIR/<folder>-first-screen.png (the
first WIDTH x HEIGHT pixels the reader sees; default DIR: /tmp) and prints what the browser laid
out: the viewport, the page's width (wider than the viewport: the reader must scroll the page
sideways), closed and with every ``<details>`` open, the top of the first figure and of the
first open table, how many pixel rows of the first figure the first screen shows and how well
they match the figure's own PNG there, and, per table box, whether its table fits or scrolls
inside it.

The layout comes from the browser itself: a copy of the page, with a small script appended
that writes the measurements into the DOM, is loaded with ``--dump-dom``. The report itself
holds no script. ``tests/figures/test_report_browser.py`` uses these functions.
"""

from __future__ import annotations

import argparse
import base64
import html
import io
import json
import math
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
"""The Chromium binaries looked for on PATH, in this order."""

_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--hide-scrollbars",
    "--force-device-scale-factor=1",  # one CSS pixel per screenshot pixel
)

_PROBE = """
<script>
window.addEventListener("load", () => {
  const box = (e) => e.getBoundingClientRect();
  const img = document.querySelector("img");
  const visible = [...document.querySelectorAll("table")].filter((t) => box(t).height > 0);
  const out = {
    width: window.innerWidth,
    height: window.innerHeight,
    scroll_width: document.documentElement.scrollWidth,
    first_image_top: img ? box(img).top + window.scrollY : null,
    first_image: img ? {  // its content box (inside the border), in page coordinates
      left: box(img).left + window.scrollX + img.clientLeft,
      top: box(img).top + window.scrollY + img.clientTop,
      width: img.clientWidth, height: img.clientHeight,
    } : null,
    first_table_top: visible.length ? box(visible[0]).top + window.scrollY : null,
  };
  // then with every <details> open, as a reader who opened them all sees the page
  document.querySelectorAll("details").forEach((d) => { d.open = true; });
  out.scroll_width_open = document.documentElement.scrollWidth;
  out.boxes = [...document.querySelectorAll("div.table-box")].map((d) => ({
    right: box(d).right, client_width: d.clientWidth, scroll_width: d.scrollWidth,
  }));
  document.body.setAttribute("data-navsim-probe", JSON.stringify(out));
});
</script>
"""


@dataclass(frozen=True)
class Layout:
    """What the browser laid out for a page (CSS pixels; tops from the top of the page)."""

    width: int
    """The viewport's width."""
    height: int
    """The viewport's height."""
    scroll_width: int
    """The page's width: above ``width`` the page scrolls sideways."""
    scroll_width_open: int
    """The page's width with every ``<details>`` open."""
    first_image_top: float | None
    """Where the first ``<img>`` starts (None: the page has none)."""
    first_image: dict[str, float] | None
    """The first ``<img>``'s content box: ``left``, ``top``, ``width``, ``height``."""
    first_table_top: float | None
    """Where the first displayed table starts (one in a closed ``<details>`` is not)."""
    boxes: list[dict[str, float]]
    """Per ``div.table-box``, every ``<details>`` open: its right edge, client and scroll width."""

    @property
    def scrolling_boxes(self) -> int:
        """How many table boxes hold a table wider than themselves (they scroll inside)."""
        return sum(b["scroll_width"] > b["client_width"] + 1 for b in self.boxes)


def find_chromium() -> str | None:
    """The first Chromium binary of ``BROWSERS`` on PATH, or None."""
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(browser: str, *args: str, timeout_s: float) -> subprocess.CompletedProcess[str]:
    # a fresh profile per call: no lock shared with another browser, nothing left behind
    with tempfile.TemporaryDirectory(prefix="navsim-chromium-") as profile:
        command = [browser, *_FLAGS, f"--user-data-dir={profile}", *args]
        return subprocess.run(
            command, capture_output=True, text=True, timeout=timeout_s, check=True
        )


def screenshot(
    report: str | Path,
    png: str | Path,
    *,
    width: int = 1400,
    height: int = 900,
    browser: str | None = None,
    timeout_s: float = 60.0,
) -> Path:
    """Screenshot the first ``width`` x ``height`` pixels of ``report`` into ``png``.

    Raises:
        FileNotFoundError: where no Chromium is on PATH and ``browser`` is not given.
        subprocess.CalledProcessError: where the browser fails.
    """
    browser = browser or find_chromium()
    if browser is None:
        raise FileNotFoundError(f"no Chromium on PATH (looked for {', '.join(BROWSERS)})")
    png = Path(png)
    url = Path(report).resolve().as_uri()
    _run(
        browser, f"--window-size={width},{height}", f"--screenshot={png}", url, timeout_s=timeout_s
    )
    return png


def layout(
    report: str | Path,
    *,
    width: int = 1400,
    height: int = 900,
    browser: str | None = None,
    timeout_s: float = 60.0,
) -> Layout:
    """Load a copy of ``report`` with a measuring script appended and read its ``Layout``.

    Raises:
        FileNotFoundError: where no Chromium is on PATH and ``browser`` is not given.
        RuntimeError: where the browser's DOM holds no measurements.
    """
    browser = browser or find_chromium()
    if browser is None:
        raise FileNotFoundError(f"no Chromium on PATH (looked for {', '.join(BROWSERS)})")
    page = Path(report).read_text(encoding="utf-8")
    page = page.replace("</body>", _PROBE + "</body>") if "</body>" in page else page + _PROBE
    with tempfile.TemporaryDirectory() as folder:
        copy = Path(folder) / "probe.html"
        copy.write_text(page, encoding="utf-8")
        dom = _run(
            browser,
            f"--window-size={width},{height}",
            "--dump-dom",
            copy.as_uri(),
            timeout_s=timeout_s,
        ).stdout
    found = re.search(r'data-navsim-probe="([^"]*)"', dom)
    if found is None:
        raise RuntimeError("the browser's DOM holds no layout measurements")
    return Layout(**json.loads(html.unescape(found.group(1))))


def first_figure_on_screen(report: str | Path, png: str | Path, page: Layout) -> tuple[int, float]:
    """How much of the report's first figure a screenshot of its first screen really shows.

    ``page`` is the report's ``Layout`` at the screenshot's width (the page uses no
    viewport-height units, so the figure's place does not depend on the window's height).

    Returns:
        (rows of the figure inside the screenshot, the correlation of those rows' grey levels
        with the same rows of the figure's own PNG, scaled to the size it is shown at: near 1
        where the screenshot shows the figure there, near 0 where it shows something else; NaN
        where no row is inside).
    """
    from PIL import Image

    found = re.search(r'<img[^>]*src="data:image/png;base64,([^"]+)"', Path(report).read_text())
    if found is None or page.first_image is None:
        return 0, math.nan
    box = {k: round(v) for k, v in page.first_image.items()}
    with Image.open(png) as image:
        shot = np.asarray(image.convert("L"), dtype=np.float64)
    top, bottom = box["top"], min(box["top"] + box["height"], shot.shape[0])
    left, right = box["left"], min(box["left"] + box["width"], shot.shape[1])
    if bottom <= top or right <= left:
        return 0, math.nan
    with Image.open(io.BytesIO(base64.b64decode(found.group(1)))) as image:
        shown = image.convert("L").resize((box["width"], box["height"]), Image.Resampling.BOX)
    figure = np.asarray(shown, dtype=np.float64)[: bottom - top, : right - left]
    seen = shot[top:bottom, left:right]
    if figure.std() == 0 or seen.std() == 0:
        return bottom - top, 0.0
    return bottom - top, float(np.corrcoef(figure.ravel(), seen.ravel())[0, 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path, help="report.html files")
    parser.add_argument("--out-dir", type=Path, default=Path(tempfile.gettempdir()))
    parser.add_argument("--width", type=int, default=1400)
    parser.add_argument("--height", type=int, default=900)
    args = parser.parse_args()
    browser = find_chromium()
    if browser is None:
        raise SystemExit(f"no Chromium on PATH (looked for {', '.join(BROWSERS)})")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for report in args.reports:
        png = args.out_dir / f"{report.resolve().parent.name}-first-screen.png"
        screenshot(report, png, width=args.width, height=args.height, browser=browser)
        page = layout(report, width=args.width, height=args.height, browser=browser)
        print(f"{report}: screenshot {png}")
        widest = max(page.scroll_width, page.scroll_width_open)
        fits = "fits" if widest <= page.width else "SCROLLS SIDEWAYS"
        print(
            f"  viewport {page.width} x {page.height}, page width {page.scroll_width}, "
            f"{page.scroll_width_open} with every <details> open ({fits})"
        )
        rows, match = first_figure_on_screen(report, png, page)
        print(
            f"  first figure at {page.first_image_top} px, first open table at "
            f"{page.first_table_top} px; the first screen shows {rows} rows of the first "
            f"figure (correlation with its PNG: {match:.3f})"
        )
        print(
            f"  {len(page.boxes)} table boxes, {page.scrolling_boxes} scroll inside: "
            + ", ".join(f"{b['scroll_width']:.0f}/{b['client_width']:.0f}" for b in page.boxes)
        )


if __name__ == "__main__":
    main()
