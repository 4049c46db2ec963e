"""MkDocs hooks (``hooks:`` in mkdocs.yml): the reference figures of results/reference/ in the site.

The figures live outside ``docs/``, in the committed reference results, and the pages link to
them by their path relative to the page's own file (``../../results/reference/paper/figures/
safe_mission.png`` from ``docs/studies/paper.md``), so the links also work where the Markdown
is read as files (GitHub). MkDocs resolves links inside ``docs/`` only: ``on_files`` adds every
image under results/reference/ to the site at its repository path (``results/reference/...``,
nothing is copied into the repository), and ``on_page_markdown`` rewrites each link that
reaches one of them into the page's link to that site file. ``mkdocs build --strict`` then
checks those links like any other.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "results" / "reference"
SUFFIXES = (".png", ".svg")
LINK = re.compile(r"(\]\()([^)\s]+)")

_mounted: set[str] = set()


def on_files(files: Files, config) -> Files:
    """Add the images under results/reference/ to the site, at their repository paths."""
    _mounted.clear()
    for path in sorted(FIGURES.rglob("*")):
        if path.suffix in SUFFIXES and path.is_file():
            uri = path.relative_to(ROOT).as_posix()
            files.append(File(uri, str(ROOT), config["site_dir"], config["use_directory_urls"]))
            _mounted.add(uri)
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Point links written relative to the page's file at the site's copies of the figures."""
    page_dir = posixpath.dirname(page.file.src_uri)

    def rewrite(match: re.Match) -> str:
        target = match.group(2)
        if "://" in target or target.startswith(("#", "/")):
            return match.group(0)
        in_repo = posixpath.normpath(posixpath.join("docs", page_dir, target))
        if in_repo not in _mounted:
            return match.group(0)
        return match.group(1) + posixpath.relpath(in_repo, page_dir or ".")

    return LINK.sub(rewrite, markdown)
