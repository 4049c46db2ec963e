"""The README's Python examples run as written (in a temporary folder)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def example(marker: str) -> str:
    text = README.read_text()
    start = text.index(f"<!-- example: {marker}")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


def test_the_custom_planner_example_runs_and_its_planner_changes_the_missions(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    code = re.sub(r"run_sweep\((.*)\)", r"run_sweep(\1, progress=False)", example("custom planner"))
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    printed = capsys.readouterr().out
    assert "results/no-way-out" in printed and "results/ways-out" in printed
    from navsim.study.results import read_sweep

    mine = read_sweep(tmp_path / "results/no-way-out").episodes
    theirs = read_sweep(tmp_path / "results/ways-out").episodes
    assert len(mine) == len(theirs) == 20
    assert (mine["escape_time_s"] == 0).all() and (theirs["escape_time_s"] > 0).any()
