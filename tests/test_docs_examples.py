"""The Python examples of the documentation pages run as written (in a temporary folder).

docs/rl.md's examples are run by tests/test_gym_rl.py (they need the ``rl`` extra); every other
page's python blocks are run here, each found by the ``<!-- example: MARKER`` comment above it.
"""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES_WITH_EXAMPLES = {
    "how-to/own-planner.md": ["custom planner", "gymnasium"],
    "how-to/dask.md": ["dask"],
}
"""Every python block of docs/ outside rl.md, by page: the markers of the examples run here."""


def example(page: str, marker: str) -> str:
    """The python code block of ``docs/PAGE`` after ``<!-- example: MARKER``."""
    text = (DOCS / page).read_text()
    start = text.index(f"<!-- example: {marker}")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


def run(page: str, code: str) -> None:
    """Run a docs example as a script of its own."""
    exec(compile(code, str(DOCS / page), "exec"), {"__name__": "__docs__"})


def quiet(code: str) -> str:
    """The example with every ``run_sweep(...)`` call's progress bar off."""
    return re.sub(r"run_sweep\((.*)\)", r"run_sweep(\1, progress=False)", code)


def test_every_python_block_of_the_docs_is_an_example_a_test_runs():
    found = {}
    for path in sorted(DOCS.rglob("*.md")):
        page = path.relative_to(DOCS).as_posix()
        text = path.read_text()
        blocks = len(re.findall(r"^```python\n", text, re.M))
        if page == "rl.md" or blocks == 0:
            continue  # rl.md: tests/test_gym_rl.py
        markers = re.findall(r"<!-- example: ([^(\n]*?)(?: \(.*\))? -->\n```python\n", text)
        assert len(markers) == blocks, f"{page}: a python block without an example marker"
        found[page] = markers
    assert found == PAGES_WITH_EXAMPLES


def test_the_custom_planner_example_runs_and_its_planner_changes_the_missions(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    page = "how-to/own-planner.md"
    run(page, quiet(example(page, "custom planner")))
    printed = capsys.readouterr().out
    assert "results/no-way-out" in printed and "results/ways-out" in printed
    from navsim.study.results import read_sweep

    mine = read_sweep(tmp_path / "results/no-way-out").episodes
    theirs = read_sweep(tmp_path / "results/ways-out").episodes
    assert len(mine) == len(theirs) == 20
    assert (mine["escape_time_s"] == 0).all() and (theirs["escape_time_s"] > 0).any()


def test_the_gymnasium_example_steps_the_world_of_its_seed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    page = "how-to/own-planner.md"
    code = example(page, "gymnasium")
    namespace = {"__name__": "__docs__"}
    exec(compile(code, str(DOCS / page), "exec"), namespace)
    env, info = namespace["env"], namespace["info"]
    assert env.unwrapped.label_names == ("id", "ood", "bg")
    assert info["t_s"] == pytest.approx(0.2)  # one control step flown
    assert env.observation_space.contains(namespace["obs"])


def test_the_dask_example_runs_its_sweep_on_a_local_cluster(tmp_path, monkeypatch, capsys):
    pytest.importorskip("distributed", reason="dask[distributed] not installed")
    monkeypatch.chdir(tmp_path)
    page = "how-to/dask.md"
    run(page, quiet(example(page, "dask")))
    assert capsys.readouterr().out.strip() == "2 episodes on the cluster"
    from navsim.study.results import read_sweep

    episodes = read_sweep(tmp_path / "results/on-dask").episodes
    assert len(episodes) == 2 and set(episodes["agent"]) == {"oracle"}
