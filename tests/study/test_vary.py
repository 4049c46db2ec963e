"""[sweep.vary] and --vary: a scenario swept over its own parameters, each variant stored apart.

Every variant's hash is checked against an independent route to it: the same scenario file
written with the field changed by hand and loaded as any scenario file is.
"""

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import SMALL

from navsim.cli.main import main
from navsim.study.results import read_sweep
from navsim.study.scenario import (
    BASE_VARIANT,
    ScenarioError,
    load_scenario,
    parse_vary,
    with_overrides,
)
from navsim.study.sweep import grid, run_sweep

RANGES = [20.0, 40.0]  # small.toml's own range is 30 m
LOOKAHEADS = [1.0, 2.0, 2.5]  # and its lookahead 1.5 m


def _with_field(tmp_path: Path, section: str, line: str, name: str, base: Path = SMALL) -> Path:
    """``base`` (small.toml) with ``line`` added to ``[section]``: a variant written by hand."""
    text = base.read_text()
    header = f"[{section}]\n"
    text = text.replace(header, header + line + "\n") if header in text else (
        text + f"\n{header}{line}\n"
    )  # fmt: skip
    path = tmp_path / name
    path.write_text(text)
    return path


def _vary_file(tmp_path: Path, table: str) -> Path:
    text = SMALL.read_text()
    assert "[sweep]" in text
    path = tmp_path / "varied.toml"
    path.write_text(text + f"\n[sweep.vary]\n{table}\n")
    return path


def test_a_two_by_three_grid_is_six_variants_and_the_base_each_keyed_apart(tmp_path):
    path = _vary_file(
        tmp_path, f'"perception.range_m" = {RANGES}\n"planner.lookahead_m" = {LOOKAHEADS}'
    )
    spec = with_overrides(load_scenario(path), agents=["oracle"], objects=[0], seeds=1)
    variants = spec.variants
    assert [v.name for v in variants][0] == BASE_VARIANT and len(variants) == 7
    # each hash is the hash of the same file with the field changed by hand
    expected = {load_scenario(SMALL).content_hash}
    for k, (r, a) in enumerate((r, a) for r in RANGES for a in LOOKAHEADS):
        one = _with_field(tmp_path, "perception", f"range_m = {r}", f"r{k}.toml")
        both = _with_field(tmp_path, "planner", f"lookahead_m = {a}", f"ra{k}.toml", one)
        expected.add(load_scenario(both).content_hash)
    assert {v.content_hash for v in variants} == expected
    assert len(grid(spec)) == 7
    out = tmp_path / "out"
    assert run_sweep(spec, out, jobs=1, progress=False).errors == 0
    with sqlite3.connect(out / "results.sqlite") as db:
        stored = {h for (h,) in db.execute("SELECT scenario_hash FROM episodes")}
    assert stored == expected
    data = read_sweep(out)
    table = data.all_episodes
    assert list(table.columns[:3]) == ["variant", "perception.range_m", "planner.lookahead_m"]
    assert table["variant"].iloc[0] == BASE_VARIANT and table["variant"].is_unique
    ranged = table.set_index("variant")
    assert (
        ranged.loc["perception.range_m=20.0,planner.lookahead_m=2.5", "planner.lookahead_m"] == 2.5
    )
    assert ranged.loc[BASE_VARIANT, "perception.range_m"] == 30.0
    assert len(data.episodes) == 1 and "variant" not in data.episodes  # the base alone


def test_one_at_a_time_varies_each_key_about_the_base(tmp_path):
    path = _vary_file(
        tmp_path,
        f'mode = "one-at-a-time"\nperception.range_m = {RANGES}\n'
        f"planner.lookahead_m = {LOOKAHEADS}",
    )  # unquoted dotted keys: TOML's nested tables, read as the same fields
    names = [v.name for v in load_scenario(path).variants]
    assert names == [
        BASE_VARIANT,
        "perception.range_m=20.0",
        "perception.range_m=40.0",
        "planner.lookahead_m=1.0",
        "planner.lookahead_m=2.0",
        "planner.lookahead_m=2.5",
    ]


def test_a_variant_equal_to_the_base_is_the_base_and_is_not_rerun(tmp_path):
    spec = with_overrides(
        load_scenario(SMALL), agents=["oracle"], objects=[0], seeds=2,
        vary=[parse_vary("perception.range_m=30,20")],
    )  # fmt: skip
    assert [v.name for v in spec.variants] == [BASE_VARIANT, "perception.range_m=20.0"]
    out = tmp_path / "out"
    plain = with_overrides(load_scenario(SMALL), agents=["oracle"], objects=[0], seeds=2)
    assert run_sweep(plain, out, jobs=1, progress=False).ran == 2
    outcome = run_sweep(spec, out, jobs=1, progress=False)
    assert (outcome.skipped, outcome.ran) == (2, 2)  # the base's rows were already there


def test_every_variant_flies_its_own_parameters(tmp_path):
    """The rows of a variant are the episodes of the hand-written file, field for field."""
    spec = with_overrides(
        load_scenario(SMALL), agents=["binary-t075"], objects=[15], seeds=2,
        vary=[parse_vary("perception.range_m=12")],
    )  # fmt: skip
    out = tmp_path / "out"
    run_sweep(spec, out, jobs=2, progress=False)
    by_hand = _with_field(tmp_path, "perception", "range_m = 12.0", "r.toml")
    alone = with_overrides(load_scenario(by_hand), agents=["binary-t075"], objects=[15], seeds=2)
    run_sweep(alone, tmp_path / "alone", jobs=1, progress=False)
    varied = read_sweep(out).all_episodes
    varied = varied[varied["variant"] == "perception.range_m=12.0"].iloc[:, 2:]
    reference = read_sweep(tmp_path / "alone").episodes
    drop = ["planner_s", "wall_s", "finished_at"]
    pd.testing.assert_frame_equal(
        varied.drop(columns=drop).reset_index(drop=True),
        reference.drop(columns=drop).reset_index(drop=True),
    )


@pytest.mark.parametrize(
    ("vary", "needle"),
    [
        ("perception.rnge_m=20", "--vary: perception.rnge_m: unknown field"),
        ("range_m=20", "--vary: range_m: unknown field"),
        (
            "perception.range_m=abc",
            "perception.range_m = abc: perception.range_m: 'abc', expected a number",
        ),
        ("perception.range_m=-5", "perception.range_m: -5, expected a number, positive"),
        ("drone.integrator=verlet", "drone.integrator: 'verlet', expected one of rk4, euler"),
        ("perception.range_m=20,20", "--vary: perception.range_m: expected distinct values"),
        ("perception.range_m", "--vary: expected SECTION.FIELD=VALUE"),
        ("perception.occlusion=3", "perception.occlusion: 3, expected true or false"),
    ],
)
def test_a_bad_vary_is_one_line_and_exit_2(vary, needle, tmp_path, capfd):
    out = tmp_path / "out"
    code = main(["sweep", str(SMALL), "--vary", vary, "--out", str(out), "--no-progress"])
    _, err = capfd.readouterr()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_a_bad_vary_in_a_file_names_the_file_and_the_key(tmp_path):
    path = _vary_file(tmp_path, '"perception.range_m" = [20.0, -1.0]')
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == (
        f"{path}: sweep.vary.perception.range_m[1]: -1.0, expected a number, positive and finite"
    )


def test_a_variant_sweep_resumed_after_sigint_completes_without_duplicates(tmp_path):
    out = tmp_path / "out"
    command = [
        sys.executable, "-m", "navsim", "sweep", str(SMALL), "--agents", "oracle,binary-t075",
        "--objects", "15", "--seeds", "6", "--vary", "perception.range_m=20,40", "--jobs", "1",
        "--no-progress", "--no-figures", "--out", str(out),
    ]  # fmt: skip
    sweep = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stored, started = 0, time.monotonic()
    while stored < 5 and time.monotonic() - started < 120:
        time.sleep(0.2)
        try:
            with sqlite3.connect(out / "results.sqlite") as db:
                (stored,) = db.execute("SELECT count(*) FROM episodes").fetchone()
        except sqlite3.Error:
            stored = 0
    sweep.send_signal(signal.SIGINT)
    _, err = sweep.communicate(timeout=60)
    assert "resume with" in err, err
    with sqlite3.connect(out / "results.sqlite") as db:
        (partial,) = db.execute("SELECT count(*) FROM episodes").fetchone()
    assert 5 <= partial < 36
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{partial} already in the store" in done.stderr
    table = pd.read_csv(out / "episodes.csv")
    keys = ["variant", "agent", "n_objects", "seed"]
    assert len(table) == 3 * 2 * 6 and not table.duplicated(keys).any()
    assert set(table["variant"]) == {
        BASE_VARIANT,
        "perception.range_m=20.0",
        "perception.range_m=40.0",
    }


def test_compare_within_a_variant_and_the_summary_per_variant(tmp_path, capsys):
    out = tmp_path / "out"
    argv = [
        "sweep", str(SMALL), "--agents", "oracle,binary-t075", "--objects", "15", "--seeds", "3",
        "--vary", "perception.range_m=12", "--jobs", "1", "--no-progress", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "Safe-mission rate in each of the 2 variants (base first):" in printed
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns[:3]) == ["variant", "perception.range_m", "agent"]
    assert len(summary) == 4 and (out / "figures" / "variants.png").exists()
    assert 'id="variants"' in (out / "report.html").read_text()  # and on the page
    # compare --variant pairs the seeds within that variant: recomputed from episodes.csv
    assert main(["compare", str(out), "--variant", "perception.range_m=12.0", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    table = pd.read_csv(out / "episodes.csv")
    mine = table[table["variant"] == "perception.range_m=12.0"]
    rates = mine.groupby("agent")["safe_mission"].mean()
    assert (row["a_rate"], row["b_rate"]) == pytest.approx((rates["oracle"], rates["binary-t075"]))
    assert row["n_pairs"] == 3
    assert main(["compare", str(out), "--variant", "nope"]) == 2


def test_a_together_variant_sets_its_fields_at_once_and_scales_the_objects(tmp_path):
    """[[sweep.vary.together]]: one variant, every field changed, hashed as the hand-written
    file; world.objects_scale draws round(N x scale) objects while the record keeps N."""
    path = _vary_file(
        tmp_path,
        '"perception.range_m" = [20.0]\n'
        "[[sweep.vary.together]]\n"
        'name = "twice-as-large"\n'
        '"world.size_m" = [160.0, 160.0, 48.0]\n'
        '"world.start_m" = [42.0, 80.0, 24.0]\n'
        '"world.goal_m" = [118.0, 80.0, 24.0]\n'
        '"world.objects_scale" = 8.0\n',
    )
    variants = load_scenario(path).variants
    assert [v.name for v in variants] == [BASE_VARIANT, "perception.range_m=20.0", "twice-as-large"]
    large = variants[2]
    by_hand = tmp_path / "large.toml"
    by_hand.write_text(
        SMALL.read_text()
        + "\n[world]\nsize_m = [160.0, 160.0, 48.0]\nstart_m = [42.0, 80.0, 24.0]\n"
        "goal_m = [118.0, 80.0, 24.0]\nobjects_scale = 8.0\n"
    )
    assert large.content_hash == load_scenario(by_hand).content_hash
    from navsim.world import scenario_world

    assert scenario_world(large.scenario, 15, 0).n_objects == 120
    assert scenario_world(variants[0].scenario, 15, 0).n_objects == 15
    out = tmp_path / "out"
    spec = with_overrides(load_scenario(path), agents=["oracle"], objects=[3], seeds=1)
    assert run_sweep(spec, out, jobs=1, progress=False).errors == 0
    table = read_sweep(out).all_episodes.set_index("variant")
    assert table.loc["twice-as-large", "n_objects"] == 3  # N as the sweep names it
    assert table.loc["twice-as-large", "world.objects_scale"] == 8.0
    assert table.loc[BASE_VARIANT, "world.objects_scale"] == 1.0


def test_a_together_name_must_be_new(tmp_path):
    path = _vary_file(
        tmp_path, '[[sweep.vary.together]]\nname = "base"\n"perception.range_m" = 20.0\n'
    )
    with pytest.raises(ScenarioError, match="the name 'base' is another variant's"):
        load_scenario(path)
