"""`navsim sweep --until-halfwidth`: seeds in blocks until every interval is tight enough."""

import io
import math
import shutil
import sqlite3
from contextlib import closing, redirect_stderr, redirect_stdout
from pathlib import Path

import pandas as pd
import pytest
from conftest import SMALL

from navsim.cli.main import main
from navsim.study.adaptive import halfwidths, sweep_until_halfwidth, wilson_halfwidth
from navsim.study.report import wilson_interval
from navsim.study.scenario import load_scenario
from navsim.study.store import DB_NAME

CELLS = 3 * 2  # small.toml: 3 agents x N [15, 30]
Z2 = 1.959963984540054**2


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def stored(folder: Path) -> pd.DataFrame:
    """The store's rows without the columns that differ run to run."""
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        rows = pd.read_sql_query("SELECT * FROM episodes ORDER BY agent, n_objects, seed", db)
    return rows.drop(columns=["planner_s", "wall_s", "finished_at"])


def test_wilson_halfwidth_by_hand():
    # all or nothing: the interval is [0, z^2 / (n + z^2)], so the half-width is half that
    for n in (1, 5, 40):
        assert wilson_halfwidth(0, n) == pytest.approx(Z2 / (n + Z2) / 2, abs=1e-12)
        assert wilson_halfwidth(n, n) == pytest.approx(Z2 / (n + Z2) / 2, abs=1e-12)
    # at one half: z sqrt(1/4n + z^2/4n^2) / (1 + z^2/n)
    n = 40
    expected = math.sqrt(Z2) * math.sqrt(0.25 / n + Z2 / (4 * n * n)) / (1 + Z2 / n)
    assert wilson_halfwidth(20, 40) == pytest.approx(expected, abs=1e-12)
    assert wilson_halfwidth(0, 0) == math.inf


def test_halfwidths_count_ok_rows_below_the_seed_count():
    rows = [
        {"agent": "a", "n_objects": 15, "seed": s, "status": "ok", "safe_mission": s % 2 == 0}
        for s in range(6)
    ] + [{"agent": "a", "n_objects": 15, "seed": 6, "status": "error", "safe_mission": None}]
    table = halfwidths(pd.DataFrame(rows), ["a", "b"], [15], seeds=4)
    a, b = table.iloc[0], table.iloc[1]
    assert (a["episodes"], a["events"]) == (4, 2)
    lo, hi = wilson_interval(2, 4)
    assert a["halfwidth"] == pytest.approx((hi - lo) / 2)
    assert b["episodes"] == 0 and b["halfwidth"] == math.inf
    with pytest.raises(ValueError):
        halfwidths(pd.DataFrame(rows), ["a"], [15], seeds=4, metric="time")


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    """An adaptive run of small.toml in blocks of 2 seeds, at most 6, target 0.3."""
    out = tmp_path_factory.mktemp("adaptive") / "out"
    code, _, err = run_cli(
        "sweep", SMALL, "--out", out, "--no-progress", "--no-figures", "--jobs", "2",
        "--until-halfwidth", "0.3", "--seed-block", "2", "--max-seeds", "6",
    )  # fmt: skip
    assert code == 0, err
    return out, err


def test_it_stops_by_the_rule_re_derived_from_the_store(adaptive):
    out, err = adaptive
    table = stored(out)
    seeds = int(table["seed"].max()) + 1
    # at 2 seeds no cell can be within 0.3 (the narrowest 2-seed half-width is 0.329)
    assert wilson_halfwidth(0, 2) > 0.3 and seeds in (4, 6)
    assert len(table) == CELLS * seeds and (table["status"] == "ok").all()
    spec = load_scenario(SMALL)
    for k in range(2, seeds + 1, 2):
        widths = halfwidths(table, spec.run_agents, spec.objects, seeds=k)["halfwidth"]
        done = widths.max() <= 0.3
        if k < seeds:
            assert not done  # it did not stop at a block that met the target
        elif seeds < 6:
            assert done  # it stopped before --max-seeds only because the target was met
        assert f"{k} seeds: widest safe_mission half-width {widths.max():.3f}" in err
    assert ("done" in err) == (seeds < 6)
    # the header gives the planned maximum, not the first block
    most = len(spec.run_agents) * len(spec.objects) * 6
    assert f"x up to 6 seeds in blocks of 2 = at most {most} episodes" in err
    assert "until every safe_mission half-width <= 0.3 ->" in err


def test_it_equals_a_plain_sweep_of_the_final_seed_count(adaptive, tmp_path):
    out, _ = adaptive
    seeds = int(stored(out)["seed"].max()) + 1
    plain = tmp_path / "plain"
    code, _, err = run_cli("sweep", SMALL, "--out", plain, "--no-progress", "--no-figures",
                           "--jobs", "1", "--seeds", seeds)  # fmt: skip
    assert code == 0, err
    pd.testing.assert_frame_equal(stored(out), stored(plain))
    assert (out / "summary.csv").read_text() == (plain / "summary.csv").read_text()
    assert (out / "comparison.csv").read_text() == (plain / "comparison.csv").read_text()


def test_a_rerun_resumes_and_a_larger_budget_goes_on(adaptive, tmp_path):
    out, _ = adaptive
    copy = Path(shutil.copytree(out, tmp_path / "copy"))
    before = stored(copy)
    seeds = int(before["seed"].max()) + 1
    spec = load_scenario(SMALL)
    outcome = sweep_until_halfwidth(spec, copy, halfwidth=0.3, block=2, max_seeds=6,
                                    progress=False, jobs=1)  # fmt: skip
    assert outcome.ran == 0 and outcome.skipped == CELLS * seeds and outcome.seeds == seeds
    pd.testing.assert_frame_equal(stored(copy), before)
    # a tighter target with room to grow runs only the new seeds, in blocks
    seen = []
    outcome = sweep_until_halfwidth(spec, copy, halfwidth=0.2, block=2, max_seeds=8,
                                    progress=False, jobs=1,
                                    on_block=lambda k, t: seen.append(k))  # fmt: skip
    assert seen == list(range(2, outcome.seeds + 1, 2)) and outcome.seeds == 8
    assert outcome.ran == CELLS * (8 - seeds) and outcome.skipped == CELLS * seeds
    assert outcome.widest_cell is not None and outcome.reached == (outcome.widest <= 0.2)
    after = stored(copy)
    pd.testing.assert_frame_equal(after[after["seed"] < seeds].reset_index(drop=True), before)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--until-halfwidth", "0"], "--until-halfwidth"),
        (["--until-halfwidth", "1.5"], "--until-halfwidth"),
        (["--until-halfwidth", "0.1", "--seeds", "5"], "--seeds"),
        (["--max-seeds", "5"], "--max-seeds: only meaningful with --until-halfwidth"),
        (["--seed-block", "5"], "--seed-block"),
        (["--halfwidth-metric", "unsafe"], "--halfwidth-metric"),
        (["--until-halfwidth", "0.1", "--halfwidth-metric", "time"], "expected one of"),
        (["--until-halfwidth", "0.1", "--max-seeds", "0"], "--max-seeds"),
    ],
)
def test_bad_until_options_are_one_line(tmp_path, extra, needle):
    out = tmp_path / "out"
    code, stdout, err = run_cli("sweep", SMALL, "--out", out, "--no-progress", *extra)
    assert code == 2 and stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert not out.exists()


def test_the_library_refuses_bad_targets(tmp_path):
    spec = load_scenario(SMALL)
    for kwargs in ({"halfwidth": 0.0}, {"halfwidth": 0.1, "block": 0},
                   {"halfwidth": 0.1, "metric": "time"}):  # fmt: skip
        with pytest.raises(ValueError):
            sweep_until_halfwidth(spec, tmp_path / "x", **kwargs)
    assert not (tmp_path / "x").exists()


def test_help_states_the_library_defaults(capsys):
    from navsim.study.adaptive import (
        DEFAULT_BLOCK,
        DEFAULT_MAX_SEEDS,
        DEFAULT_METRIC,
        HALFWIDTH_METRICS,
    )

    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"stop at M seeds (default: {DEFAULT_MAX_SEEDS})" in text
    assert f"seeds per block (default: {DEFAULT_BLOCK})" in text
    assert f"{DEFAULT_METRIC} (default)" in text
    assert all(metric in text for metric in HALFWIDTH_METRICS)


def test_the_seed_counts_the_documentation_quotes():
    def widest(n):  # the widest half-width over every rate k / n
        return max(wilson_halfwidth(k, n) for k in range(n + 1))

    for target, extreme, worst in [(0.1, 16, 93), (0.05, 35, 381)]:
        assert wilson_halfwidth(0, extreme) <= target < wilson_halfwidth(0, extreme - 1)
        assert widest(worst) <= target < widest(worst - 1)
