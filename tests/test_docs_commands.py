"""Every command the README and the docs show is read by navsim's own parser; the cheap ones run.

What counts as a shown command: in README.md and every page under docs/, each line of a
```bash, ```sh, ```shell or ```console block (after its ``$ `` prompt) or a bare ``` block (only
its lines that start with ``navsim``), a trailing backslash joining the next line and ``&&``
splitting it, every part that starts with ``navsim`` or runs a script of ``benchmarks/``; and
every inline code span of the prose that starts with ``navsim`` or ``python benchmarks/``.

- **Parsed, all of them.** A navsim command goes through ``navsim.cli.main.build_parser()``
  (abbreviated options refused), so every subcommand and flag shown exists, spelt out, and
  every value is well-formed (numbers, lists, choices); a synopsis's ``[optional]`` groups are
  parsed as if given. A benchmark script's arguments go through its own argparse parser
  (stopped right after parsing); a script without one must be shown without arguments or be
  run. An inline span that is a bare command name
  (``navsim render``) or names an option without its value (``navsim sweep --agents``) is a
  mention, not a command, and is not parsed.
- **Run, the cheap ones** (``RUN``): in a temporary folder per page, in the page's order, after
  writing the files the page itself shows (its example model, its CSV, its scenario), with the
  committed ``results/reference`` linked in. Where the docs show what a command prints (a
  ``console`` block's output, a comparison table), the output must be that, wall times aside.
- **Not run** (``NOT_RUN``): every other block command, each matched by a pattern with the
  reason. A command run on one page counts as run wherever else it is shown. Every ``RUN`` entry
  and every pattern must match a shown command, so neither list goes stale.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import runpy
import shlex
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from navsim.cli.argtypes import UsageError
from navsim.cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
SHELL_FENCES = {"bash", "sh", "shell", "console", ""}

RUN = {
    "getting-started.md": [
        "navsim run --agent oracle --objects 60 --seed 3",
        "navsim run --agent binary-t075 --objects 60 --seed 37",
        "navsim run --agent yolov8-aot-m1 --objects 60 --seed 1 --json",
        "navsim run --agent binary-t075 --objects 60 --seed 3 --trace t.json",
        "navsim run --agent yolov8-aot-m0 --objects 30 --seed 2 --plot episode.png",
    ],
    "how-to/rare-events.md": [
        "navsim estimate --agent yolov8-aot-m1 --objects 15 --event collision --episodes 20",
    ],
    "how-to/schemas.md": [
        "navsim schema model --out model.schema.json",
        "navsim schema scenario --out scenario.schema.json",
    ],
    "how-to/add-a-model.md": [
        "navsim perception validate models/mydet.toml",
        "navsim perception show models/mydet.toml",
        "navsim perception list",
        "navsim run --agent models/mydet.toml --objects 30 --seed 0",
    ],
    "how-to/from-detections.md": [
        "navsim perception from-detections detections.csv --out models/mydet.toml",
        "navsim perception validate models/mydet.toml",
        "navsim perception show models/mydet.toml",
    ],
    "how-to/kilometre-worlds.md": [
        "navsim run --scenario km.toml --agent oracle --objects 11700 --seed 0",
    ],
    "studies/paper.md": [
        "navsim compare results/reference/paper --pairs binary-t025:yolov8-aot-m0,"
        "binary-t025:yolov8-aot-m1,binary-t025:frcnn-aot-m0,binary-t025:frcnn-aot-m1,"
        "binary-t075:yolov8-aot-m0,binary-t075:yolov8-aot-m1,binary-t075:frcnn-aot-m0,"
        "binary-t075:frcnn-aot-m1 --objects 15,30,60,90",
    ],
    "studies/same-detector.md": [
        "navsim compare results/reference/same-detector --pairs yolov8-aot-m0:yolov8-aot-m0-"
        "collapsed,yolov8-aot-m1:yolov8-aot-m1-collapsed,frcnn-aot-m0:frcnn-aot-m0-collapsed,"
        "frcnn-aot-m1:frcnn-aot-m1-collapsed",
        "navsim compare results/reference/same-detector --metric unsafe --pairs yolov8-aot-m0:"
        "yolov8-aot-m0-collapsed,yolov8-aot-m1:yolov8-aot-m1-collapsed,frcnn-aot-m0:frcnn-aot-m0-"
        "collapsed,frcnn-aot-m1:frcnn-aot-m1-collapsed",
    ],
    "benchmarks.md": ["python benchmarks/reference_summary.py"],
}
"""Per page (relative to docs/), the commands run there, in the page's order."""

NOT_RUN = [
    (
        r"^navsim sweep\b",
        "a sweep flies tens to thousands of episodes in worker processes: "
        "tests/study/test_sweep.py and tests/cli run sweeps on small grids",
    ),
    (
        r"--backend dask",
        "needs a running Dask scheduler at that address: tests/study/"
        "test_sweep.py runs the Dask backend on a LocalCluster, tests/test_docs_examples.py the "
        "Dask page's example",
    ),
    (r"^navsim view\b", "opens a window: needs a display"),
    (
        r"^navsim estimate .*(--method ce|--method split|--until-rel-halfwidth)",
        "thousands of episodes: tests/study/test_estimate.py runs ce, tests/study/test_split.py "
        "split, on a toy world with a known answer and through the command on a small budget",
    ),
    (
        r"^navsim render\b",
        "needs OSMesa (or a GPU) and encodes 300 frames: "
        "tests/figures/test_render.py renders, skipped without OSMesa",
    ),
    (
        r"^navsim check-planner\b",
        "about 4 minutes on 2 cores (BIT* at 1 s per solve): "
        "tests/planner/test_ompl_check.py checks small worlds",
    ),
    (
        r"^navsim plot-episode .*--animate",
        "the GIF takes about 8 s: "
        "tests/figures/test_episode_picture.py draws and animates a trace through this command",
    ),
    (
        r"^navsim robustness results/reference/robustness\b",
        "about 10 s over the committed "
        "12,600 episodes: tests/study/test_robustness_reference.py recomputes its verdicts",
    ),
    (r"\b(OUT|DIR|A,B|A:B|A,B,C)\b", "OUT, DIR, A, B stand for the user's own folders and agents"),
    (
        r"path/to/|my-study\.toml|my-detector\.toml|\bmine\b|results/my",
        "names the user's own files or folders",
    ),
    (
        r"val_gt\.json|val_dets\.json",
        "the detector's own COCO files: "
        "tests/perception/test_coco_cli.py runs from-coco on generated ones",
    ),
    (
        r"\b(scores|objectness|ranged)\.csv\b",
        "the user's own tables: "
        "tests/perception/test_from_detections.py runs every rule and the range bins",
    ),
    (
        r"results/same-detector\b",
        "the folder of the sweep shown above it: the same comparison of the committed run "
        "(results/reference/same-detector) is run, and its tables checked, on "
        "studies/same-detector.md",
    ),
    (
        r"^python benchmarks/",
        "a benchmark (seconds to minutes, on an idle machine): its arguments are parsed",
    ),
]
"""(pattern, reason): every shown command that is not run matches one of these."""

INLINE_NOT_PARSED = {
    "navsim run --seed s": "s stands for a seed in docs/rl.md's prose",
}
"""Inline spans that are neither a command nor a mention, with the reason."""


@dataclass
class Shown:
    """A command as the docs show it: where, its text, and the output shown under it."""

    page: str
    line: int
    argv: list[str]
    inline: bool = False
    output: list[str] | None = None  # a console block's lines under the command
    text: str = field(init=False)

    def __post_init__(self):
        self.text = " ".join(self.argv)

    def __str__(self):
        return f"{self.page}:{self.line}: {self.text}"


def page_name(path: Path) -> str:
    return "README.md" if path == ROOT / "README.md" else path.relative_to(DOCS).as_posix()


def commands_of(argv: list[str]) -> list[list[str]]:
    """The navsim and benchmark commands of one shell line's tokens, split at ``&&``."""
    parts, current = [], []
    for token in argv:
        if token == "&&":
            parts.append(current)
            current = []
        else:
            current.append(token)
    parts.append(current)
    return [
        p
        for p in parts
        if p
        and (
            p[0] == "navsim"
            or (p[0] in ("python", "python3") and len(p) > 1 and p[1].startswith("benchmarks/"))
        )  # fmt: skip
    ]


def block_commands(path: Path) -> list[Shown]:
    lines, found = path.read_text().splitlines(), []
    fence, i = None, 0
    while i < len(lines):
        line, number = lines[i], i + 1
        i += 1
        if line.startswith("```"):
            fence = line[3:].strip() if fence is None else None
            continue
        if fence is None or fence not in SHELL_FENCES:
            continue
        if fence == "console":
            if not line.startswith("$ "):
                continue
            line = line[2:]
        elif fence == "" and not line.startswith("navsim "):
            continue  # a bare block's other lines are output
        while line.endswith("\\") and i < len(lines):
            line, i = line[:-1] + " " + lines[i].strip(), i + 1
        output = None
        if fence == "console":
            output, j = [], i
            while j < len(lines) and not lines[j].startswith(("$ ", "```")):
                output.append(lines[j])
                j += 1
        for argv in commands_of(shlex.split(line, comments=True)):
            found.append(Shown(page_name(path), number, argv, output=output))
    return found


def inline_commands(path: Path) -> list[Shown]:
    text = path.read_text()
    prose = re.sub(r"^```.*?^```", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S | re.M)
    found = []
    for match in re.finditer(r"`((?:navsim\s|python\s+benchmarks/)[^`]*)`", prose):
        number = prose.count("\n", 0, match.start()) + 1
        found.append(Shown(page_name(path), number, shlex.split(match.group(1)), inline=True))
    return found


BLOCKS = [shown for path in PAGES for shown in block_commands(path)]
INLINE = [shown for path in PAGES for shown in inline_commands(path)]
RUN_TEXTS = {text for texts in RUN.values() for text in texts}


def no_abbreviations(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The parser and its subcommands' parsers, refusing abbreviated options (``--resu``)."""
    parser.allow_abbrev = False
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for subparser in action.choices.values():
                no_abbreviations(subparser)
    return parser


def parse_navsim(argv: list[str]) -> None:
    """``navsim ARGV`` through the real parser; a synopsis's ``[...]`` groups as if given.

    The docs spell every option out: an abbreviation, which argparse would accept, fails.
    """
    args = [a.removeprefix("[").removesuffix("]") for a in argv[1:]]
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            no_abbreviations(build_parser()).parse_args(args)
        except SystemExit as exc:  # --help
            assert exc.code == 0, argv


class _Parsed(Exception):
    pass


def parse_script(argv: list[str], monkeypatch) -> None:
    """A benchmark script's arguments through its own argparse parser, stopped after parsing."""
    script = ROOT / argv[1]
    assert script.is_file(), f"no such script: {argv[1]}"
    if "argparse" not in script.read_text():
        assert len(argv) == 2 or " ".join(argv) in RUN_TEXTS, f"{argv[1]} takes no arguments"
        return
    parse = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise _Parsed(parse(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    monkeypatch.setattr(sys, "argv", [str(script), *argv[2:]])
    with pytest.raises(_Parsed):
        runpy.run_path(str(script), run_name="__main__")


def is_mention(argv: list[str], error: UsageError) -> bool:
    """A bare command name (``navsim perception collapse``) or an option without its value."""
    if all(re.fullmatch(r"[a-z][a-z-]*", a) for a in argv[1:]):
        return True
    return argv[-1].startswith("--") and "expected one argument" in str(error)


def test_the_docs_show_commands_and_every_page_is_read():
    pages = {s.page for s in BLOCKS}
    assert {"README.md", "getting-started.md", "how-to/sweeps.md", "from-coco.md"} <= pages
    assert len(BLOCKS) > 60 and len(INLINE) > 20


@pytest.mark.parametrize("shown", BLOCKS, ids=str)
def test_every_block_command_parses(shown, monkeypatch):
    if shown.argv[0] == "navsim":
        parse_navsim(shown.argv)
    else:
        parse_script(shown.argv, monkeypatch)


@pytest.mark.parametrize("shown", INLINE, ids=str)
def test_every_inline_command_parses_or_is_a_mention(shown, monkeypatch):
    if shown.text in INLINE_NOT_PARSED:
        return
    if shown.argv[0] != "navsim":
        parse_script(shown.argv, monkeypatch)
        return
    try:
        parse_navsim(shown.argv)
    except UsageError as exc:
        assert is_mention(shown.argv, exc), f"{shown}: {exc}"


def reason_not_run(text: str) -> str | None:
    return next((why for pattern, why in NOT_RUN if re.search(pattern, text)), None)


def test_every_block_command_is_run_or_says_why_not():
    missing = [str(s) for s in BLOCKS if s.text not in RUN_TEXTS and not reason_not_run(s.text)]
    assert not missing, "run these or add a NOT_RUN pattern with the reason:\n" + "\n".join(missing)


def test_neither_list_is_stale():
    for page, texts in RUN.items():
        shown = [s.text for s in BLOCKS if s.page == page]
        for text in texts:
            assert text in shown, f"RUN[{page!r}]: not shown on the page: {text}"
        order = [shown.index(text) for text in texts]
        assert order == sorted(order), f"RUN[{page!r}]: not in the page's order"
    not_run = [s.text for s in BLOCKS if s.text not in RUN_TEXTS]
    for pattern, _ in NOT_RUN:
        assert any(re.search(pattern, t) for t in not_run), f"NOT_RUN: {pattern!r} matches nothing"
    inline = {s.text for s in INLINE}
    assert set(INLINE_NOT_PARSED) <= inline


# ------------------------------------------------------------------------ running them


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(info string, body) of every fenced block of a Markdown text, in order."""
    blocks, info, body = [], None, []
    for line in text.splitlines(keepends=True):
        if not line.startswith("```"):
            body.append(line)
        elif info is None:
            info, body = line[3:].strip(), []
        else:
            blocks.append((info, "".join(body)))
            info = None
    return blocks


def fenced(page: str, info: str, after: str | None = None) -> str:
    """The first ```INFO block of docs/PAGE (after the text ``after``, when given)."""
    text = (DOCS / page).read_text()
    if after is not None:
        text = text[text.index(after) :]
    return next(body for kind, body in fenced_blocks(text) if kind == info)


def setup_add_a_model(folder: Path) -> None:
    """The page's example model file, as models/mydet.toml (named after its file)."""
    model = fenced("how-to/add-a-model.md", "toml", after="## The model file")
    assert tomllib.loads(model)["name"] == "yolov8-aot-m1"
    (folder / "models").mkdir()
    text = model.replace('name = "yolov8-aot-m1"', 'name = "mydet"', 1)
    (folder / "models" / "mydet.toml").write_text(text)


def setup_from_detections(folder: Path) -> None:
    (folder / "detections.csv").write_text(fenced("how-to/from-detections.md", "csv"))
    (folder / "models").mkdir()


def setup_kilometre_worlds(folder: Path) -> None:
    (folder / "km.toml").write_text(
        fenced("how-to/kilometre-worlds.md", "toml", after="<!-- example: km.toml")
    )


SETUP = {
    "how-to/add-a-model.md": setup_add_a_model,
    "how-to/from-detections.md": setup_from_detections,
    "how-to/kilometre-worlds.md": setup_kilometre_worlds,
}


def without_wall(lines: list[str]) -> list[str]:
    """Output lines less the wall-time line, which depends on the machine."""
    return [line for line in lines if not line.startswith("  wall ")]


def tables_shown(page: str, metric: str) -> list[list[str]]:
    """The comparison tables of docs/PAGE for METRIC (bare blocks that start ``METRIC:``)."""
    blocks = fenced_blocks((DOCS / page).read_text())
    return [
        body.splitlines() for kind, body in blocks if not kind and body.startswith(f"{metric}: ")
    ]


def check_output(shown: Shown, stdout: str, folder: Path) -> None:
    """What the docs say the command prints, or writes."""
    text, printed = shown.text, stdout.splitlines()
    for other in BLOCKS:  # every console output shown for this command, on any page
        if other.text == text and other.output:
            assert without_wall(printed) == without_wall(other.output), str(other)
    if "--json" in shown.argv:
        assert json.loads(stdout)["outcome"] in {"goal", "collision", "stuck", "timeout"}
    if "--trace" in shown.argv or "--plot" in shown.argv:
        written = shown.argv[shown.argv.index("--trace" if "--trace" in text else "--plot") + 1]
        assert (folder / written).stat().st_size > 0
    if shown.argv[:2] == ["navsim", "compare"]:
        metric = shown.argv[shown.argv.index("--metric") + 1] if "--metric" in text else None
        tables = tables_shown(shown.page, metric or "safe_mission")
        assert tables, f"{shown}: no table shown for it"
        for table in tables:
            assert [row for row in table if row not in printed] == [], str(shown)
    if shown.argv[:3] == ["navsim", "perception", "from-detections"]:
        prose = " ".join((DOCS / shown.page).read_text().split())
        assert f"`{printed[0]}`" in prose, "the page quotes what it prints"


def run_shown(shown: Shown, monkeypatch, capsys) -> str:
    if shown.argv[0] == "navsim":
        code = main(shown.argv[1:])
        captured = capsys.readouterr()
        assert code == 0, f"{shown}: exit {code}: {captured.err}"
        return captured.out
    monkeypatch.setattr(sys, "argv", [str(ROOT / shown.argv[1]), *shown.argv[2:]])
    runpy.run_path(str(ROOT / shown.argv[1]), run_name="__main__")
    return capsys.readouterr().out


@pytest.mark.parametrize("page", sorted(RUN))
def test_the_pages_commands_run_as_shown(page, tmp_path, monkeypatch, capsys):
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "reference").symlink_to(ROOT / "results" / "reference")
    if page in SETUP:
        SETUP[page](tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("NAVSIM_MODELS", raising=False)  # user models: ./models
    shown_here = {s.text: s for s in BLOCKS if s.page == page}
    for text in RUN[page]:
        shown = shown_here[text]
        stdout = run_shown(shown, monkeypatch, capsys)
        check_output(shown, stdout, tmp_path)


# ------------------------------------------------------------------------ the README's links


def slug(heading: str) -> str:
    """A heading's anchor, as GitHub and MkDocs' toc both make it for these headings."""
    text = re.sub(r"[^\w\s-]", "", heading.strip().lower())
    return re.sub(r"\s", "-", text)


def anchors(path: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.*)$", text, re.M)}


def test_the_readmes_links_resolve():
    """The front page lives outside the site (mkdocs build --strict checks the site's links);
    its links are relative to the repository root, for GitHub."""
    path = ROOT / "README.md"
    for target in re.findall(r"\]\(([^)\s]+)\)", path.read_text()):
        if "://" in target:
            continue
        file, _, anchor = target.partition("#")
        linked = ROOT / file if file else path
        assert linked.exists(), f"README.md: no such file: {target}"
        if anchor:
            assert anchor in anchors(linked), f"README.md: no such anchor: {target}"


def test_every_repository_file_the_docs_name_exists():
    """Paths of the repository the pages name (code spans, links, pictures) are there."""
    named = set()
    for path in PAGES:
        for match in re.finditer(
            r"(?<![\w/.-])((?:navsim|tests|benchmarks|scenarios|results/reference|docs)/"
            r"[\w./-]+\.(?:py|toml|md|png|csv|html))\b",
            path.read_text(),
        ):
            named.add((page_name(path), match.group(1)))
    assert len(named) > 50
    missing = sorted(f"{page}: {file}" for page, file in named if not (ROOT / file).exists())
    assert not missing, "\n".join(missing)
