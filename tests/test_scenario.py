import dataclasses
import tomllib
from pathlib import Path

import pytest

from navsim.cli import main
from navsim.config import Scenario
from navsim.scenario import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    SECTIONS,
    ScenarioError,
    load_scenario,
    with_overrides,
)

CORPUS = Path(__file__).parent / "scenarios"
SMALL = CORPUS / "small.toml"

# file of the malformed corpus -> (field the message must name, words it must contain)
MALFORMED = {
    "bad_unknown_top": ("colour", "unknown key"),
    "bad_unknown_key": ("drone.max_sped_mps", "unknown key"),
    "bad_type": ("drone.dt_s", "expected a number, got 'fast'"),
    "bad_list_length": ("world.size_m", "expected a list of 3 numbers"),
    "bad_list_element": ("world.start_m", "expected a number, got 'middle'"),
    "bad_negative_seeds": ("sweep.seeds", "got -3"),
    "bad_float_seeds": ("sweep.seeds", "got 2.5"),
    "bad_objects_not_list": ("sweep.objects", "got 15"),
    "bad_objects_negative": ("sweep.objects", "got [15, -30]"),
    "bad_objects_repeated": ("sweep.objects", "distinct"),
    "bad_sweep_key": ("sweep.seed", "unknown key"),
    "bad_unknown_model": ("agents.mine", "no-such-model"),
    "bad_missing_model_file": ("agents.mine", "missing.toml"),
    "bad_timestep": ("drone.physics_timestep_s", "must divide"),
    "bad_not_toml": (None, "not valid TOML"),
    "bad_empty_agents": ("agents", "expected a table"),
    "bad_baseline": ("sweep.baseline", "'nobody'"),
    "bad_bool": ("perception.remember_out_of_range", "expected true or false, got 1"),
    "bad_section_not_table": ("drone", "expected a table"),
    "bad_radius_range": ("world.radius_range_m", "0 < lo <= hi"),
    "bad_nan": ("perception.range_m", "got nan"),
    "bad_goal_at_start": ("world.goal_m", "farther than world.goal_radius_m"),
}


def test_the_corpus_is_complete():
    assert {p.stem for p in CORPUS.glob("bad_*.toml")} == set(MALFORMED)


@pytest.mark.parametrize("stem", sorted(MALFORMED))
def test_malformed_scenario_is_one_error_naming_file_and_field(stem):
    path = CORPUS / f"{stem}.toml"
    field, words = MALFORMED[stem]
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message
    prefix = f"{path}: {field}: " if field else f"{path}: "
    assert message.startswith(prefix), message
    assert words in message


@pytest.mark.parametrize("stem", sorted(MALFORMED))
def test_malformed_scenario_exits_2_with_one_line_and_writes_nothing(stem, tmp_path, capsys):
    path = CORPUS / f"{stem}.toml"
    field, words = MALFORMED[stem]
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"navsim sweep: {path}: {field or 'not valid TOML'}")
    assert words in lines[0]
    assert captured.out == ""
    assert not out.exists()


def test_missing_file_is_one_line(tmp_path):
    with pytest.raises(ScenarioError, match=r"nope\.toml: cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_small_scenario_loads():
    spec = load_scenario(SMALL)
    assert spec.scenario.name == "small"
    assert spec.run_agents == ("oracle", "binary-t075", "yolov8-aot-m0")
    assert spec.objects == (15, 30) and spec.seeds == 3 and spec.baseline == "oracle"
    assert spec.scenario.scoring.time_limit_s == 60.0
    assert spec.scenario.drone == Scenario().drone
    assert spec.text == SMALL.read_text()


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path):
    spec = load_scenario(path)
    assert spec.agents and spec.objects and spec.seeds >= 1
    assert spec.baseline is None or spec.baseline in spec.agents


def test_paper_scenario_is_the_papers_setup_with_every_parameter_written_out():
    assert DEFAULT_SCENARIO.name == "paper.toml"
    spec = load_scenario(DEFAULT_SCENARIO)
    assert spec.objects == (15, 30, 60, 90, 120, 180, 240)
    assert spec.seeds == 40
    assert spec.baseline == "oracle"
    assert set(spec.agents) == {
        "oracle", "binary-t025", "binary-t075",
        "yolov8-aot-m0", "yolov8-aot-m1", "frcnn-aot-m0", "frcnn-aot-m1",
    }  # fmt: skip
    data = tomllib.loads(DEFAULT_SCENARIO.read_text())
    for section, cls in SECTIONS.items():
        written = set(data[section])
        assert written == {f.name for f in dataclasses.fields(cls)}, section
    # the written values are the defaults of navsim.config (README: paper values and defaults)
    assert spec.scenario == Scenario(name="paper")


def test_agent_model_paths_are_relative_to_the_scenario_file(tmp_path):
    model = (SCENARIO_DIR / "perception" / "yolov8-aot-m0.toml").read_text()
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "yolov8-aot-m0.toml").write_text(model)
    (tmp_path / "s.toml").write_text('[agents]\nmine = "models/yolov8-aot-m0.toml"\n')
    spec = load_scenario(tmp_path / "s.toml")
    assert spec.agents["mine"].model.matrix.tolist() == (
        load_scenario(SMALL).agents["yolov8-aot-m0"].model.matrix.tolist()
    )
    assert spec.baseline is None  # no oracle, no baseline given


def test_overrides_narrow_and_widen_the_grid():
    spec = load_scenario(SMALL)
    narrowed = with_overrides(spec, agents=["yolov8-aot-m0", "oracle"], objects=[0], seeds=7)
    assert narrowed.run_agents == ("yolov8-aot-m0", "oracle")
    assert narrowed.objects == (0,) and narrowed.seeds == 7
    assert narrowed.agents == spec.agents
    unchanged = with_overrides(spec)
    assert (unchanged.run_agents, unchanged.objects, unchanged.seeds) == (
        spec.run_agents, spec.objects, spec.seeds,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"agents": ["oracle", "nobody"]}, "--agents: 'nobody' is neither an agent of"),
        ({"agents": ["oracle", "missing.toml"]}, "--agents: missing.toml: "),
        ({"agents": ["oracle", "oracle"]}, "--agents: expected one or more distinct"),
        ({"agents": []}, "--agents: expected one or more distinct"),
        ({"objects": [15, 15]}, "--objects: expected distinct"),
        ({"objects": [-1]}, "--objects:"),
        ({"objects": []}, "--objects:"),
        ({"seeds": 0}, "--seeds:"),
    ],
)
def test_bad_overrides_are_scenario_errors(overrides, needle):
    with pytest.raises(ScenarioError) as caught:
        with_overrides(load_scenario(SMALL), **overrides)
    assert needle in str(caught.value) and "\n" not in str(caught.value)


def _variant(tmp_path: Path, old: str, new: str, name: str = "variant.toml") -> Path:
    text = SMALL.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def test_content_hash_ignores_comments_description_grid_and_location(tmp_path):
    reference = load_scenario(SMALL).content_hash
    assert len(reference) == 64 and reference == load_scenario(SMALL).content_hash
    same = [
        _variant(tmp_path, "# A small", "# An edited comment. A small", "a.toml"),
        _variant(tmp_path, 'description = "test', 'description = "edited', "b.toml"),
        _variant(tmp_path, "seeds = 3", "seeds = 9", "c.toml"),
        _variant(tmp_path, "objects = [15, 30]", "objects = [0, 240]", "d.toml"),
        _variant(tmp_path, "[scoring]", "[scoring]\nzone_id_m = 3.0", "e.toml"),  # a default
    ]
    for path in same:
        assert load_scenario(path).content_hash == reference, path.name
    narrowed = with_overrides(load_scenario(SMALL), agents=["oracle"], seeds=1)
    assert narrowed.content_hash == reference


def test_content_hash_changes_with_anything_that_decides_an_outcome(tmp_path):
    reference = load_scenario(SMALL).content_hash
    changed = [
        _variant(tmp_path, "time_limit_s = 60.0", "time_limit_s = 61.0", "a.toml"),
        _variant(tmp_path, "[scoring]", "[drone]\nmax_speed_mps = 3.0\n[scoring]", "b.toml"),
        _variant(
            tmp_path, 'yolov8-aot-m0 = "yolov8-aot-m0"', 'yolov8-aot-m0 = "frcnn-aot-m0"', "c.toml"
        ),  # fmt: skip
        _variant(tmp_path, 'binary-t075 = "binary-t075"', 'binary = "binary-t075"', "d.toml"),
        _variant(tmp_path, "[scoring]", "[perception]\nrange_m = 20.0\n[scoring]", "e.toml"),
    ]
    hashes = {load_scenario(path).content_hash for path in changed}
    assert reference not in hashes and len(hashes) == len(changed)
