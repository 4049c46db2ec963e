import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIO_CORPUS, SMALL

from navsim.cli.main import main
from navsim.config import Scenario
from navsim.study.scenario import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    SECTIONS,
    ScenarioError,
    load_scenario,
    with_overrides,
)

# file of the malformed corpus -> (field the message must name, words it must contain)
MALFORMED = {
    "bad_unknown_top": ("colour", "unknown key"),
    "bad_unknown_key": ("drone.max_sped_mps", "unknown key"),
    "bad_type": ("drone.dt_s", "'fast', expected a number"),
    "bad_list_length": ("world.size_m", "expected a list of 3 numbers"),
    "bad_list_element": ("world.start_m[2]", "'middle', expected a finite number"),
    "bad_negative_seeds": ("sweep.seeds", "-3, expected an integer >= 1"),
    "bad_float_seeds": ("sweep.seeds", "2.5, expected an integer >= 1"),
    "bad_objects_not_list": ("sweep.objects", "15, expected a non-empty list"),
    "bad_objects_negative": ("sweep.objects[1]", "-30, expected an integer >= 0"),
    "bad_objects_repeated": ("sweep.objects", "distinct"),
    "bad_sweep_key": ("sweep.seed", "unknown key"),
    "bad_unknown_model": ("agents.mine", "no-such-model"),
    "bad_missing_model_file": ("agents.mine", "missing.toml"),
    "bad_timestep": ("drone.physics_timestep_s", "must divide"),
    "bad_not_toml": (None, "not valid TOML"),
    "bad_empty_agents": ("agents", "expected a table"),
    "bad_baseline": ("sweep.baseline", "'nobody'"),
    "bad_compare_to": ("sweep.compare_to", "'nobody'"),
    "bad_compare_to_type": ("sweep.compare_to", "3, expected an agent name or a list of them"),
    "bad_compare_pairs": ("sweep.compare_pairs[1]", "['oracle', 'oracle'], expected a pair"),
    "bad_bool": ("perception.remember_out_of_range", "1, expected true or false"),
    "bad_section_not_table": ("drone", "expected a table"),
    "bad_radius_range": ("world.radius_range_m", "0 < lo <= hi"),
    "bad_nan": ("perception.range_m", "nan, expected a number, positive and finite"),
    "bad_zone_to": ("scoring.zone_to", "centre, surface"),
    "bad_body_allowance": ("planner.body_allowance_m", "-0.1, expected a number, >= 0"),
    "bad_fov_negative": ("perception.fov_deg", "-10.0, expected a full cone angle in (0, 360]"),
    "bad_fov_over_360": ("perception.fov_deg", "400, expected a full cone angle in (0, 360]"),
    "bad_keep_probability": ("perception.redraw_keep_probability", "1.5, expected a probability"),
    "bad_occlusion_not_bool": ("perception.occlusion", "'yes', expected true or false"),
    "bad_heading_speed": ("perception.heading_min_speed_mps", "0.0, expected a finite speed"),
    "bad_bins_short_of_range": ("agents.short", "end at 20 m, below the sensing range"),
    "bad_agent_perception": ("agents.narrow.perception.fov_deg", "0.0, expected a full cone angle"),
    "bad_agent_perception_key": ("agents.narrow.perception.fov", "unknown key"),
    "bad_agent_detection": ("agents.weak.detection.ood", "1.5, expected a probability"),
    "bad_agent_key": ("agents.narrow.sensor", "unknown key"),
    "bad_agent_no_model": ("agents.narrow.model", "missing, expected a perception model"),
    "bad_goal_at_start": ("world.goal_m", "farther than world.goal_radius_m"),
}


def test_the_corpus_is_complete():
    assert {p.stem for p in SCENARIO_CORPUS.glob("bad_*.toml")} == set(MALFORMED)


@pytest.mark.parametrize("stem", sorted(MALFORMED))
def test_malformed_scenario_is_one_error_naming_file_and_field(stem):
    path = SCENARIO_CORPUS / f"{stem}.toml"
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
    path = SCENARIO_CORPUS / f"{stem}.toml"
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
    assert set(spec.compare_to) <= set(spec.agents)


def test_compare_to_takes_a_name_or_a_list(tmp_path):
    agents = '[agents]\noracle = "oracle"\nb = "binary-t075"\nm = "yolov8-aot-m0"\n'
    (tmp_path / "one.toml").write_text('[sweep]\ncompare_to = "b"\n' + agents)
    (tmp_path / "two.toml").write_text('[sweep]\ncompare_to = ["m", "b"]\n' + agents)
    assert load_scenario(tmp_path / "one.toml").compare_to == ("b",)
    assert load_scenario(tmp_path / "two.toml").compare_to == ("m", "b")
    assert load_scenario(SMALL).compare_to == ()
    (tmp_path / "pairs.toml").write_text('[sweep]\ncompare_pairs = [["m", "b"]]\n' + agents)
    assert load_scenario(tmp_path / "pairs.toml").compare_pairs == (("m", "b"),)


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
    # the written values are the defaults of navsim.config (docs/explanations/episode.md: the
    # paper values and defaults)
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


def test_opt_in_sensing_fields_enter_the_hash_only_away_from_their_defaults(tmp_path):
    plain = tmp_path / "plain.toml"
    plain.write_text('name = "s"\n[agents]\noracle = "oracle"\n')
    spelled = tmp_path / "spelled.toml"
    spelled.write_text(
        'name = "s"\n[agents]\noracle = "oracle"\n[perception]\nfov_deg = 360.0\n'
        "occlusion = false\n"
        "redraw_keep_probability = 0.0\nheading_min_speed_mps = 0.1\n"
    )
    narrow = tmp_path / "narrow.toml"
    narrow.write_text('name = "s"\n[agents]\noracle = "oracle"\n[perception]\nfov_deg = 90.0\n')
    hashes = [load_scenario(p).content_hash for p in (plain, spelled, narrow)]
    assert hashes[0] == hashes[1] != hashes[2]


def test_a_models_detection_table_enters_the_hash(tmp_path):
    model = (SCENARIO_DIR / "perception" / "yolov8-aot-m0.toml").read_text()
    (tmp_path / "yolov8-aot-m0.toml").write_text(model)
    (tmp_path / "detecting").mkdir()
    detecting = model + "\n[detection]\nid = 0.9\nood = 0.5\nbg = 1.0\n"
    (tmp_path / "detecting" / "yolov8-aot-m0.toml").write_text(detecting)
    hashes = []
    for folder in (".", "detecting"):
        scenario = tmp_path / f"s-{folder.strip('.') or 'plain'}.toml"
        scenario.write_text(f'name = "s"\n[agents]\nm0 = "{folder}/yolov8-aot-m0.toml"\n')
        hashes.append(load_scenario(scenario).content_hash)
    assert hashes[0] != hashes[1]


def test_an_agent_table_gives_that_agent_its_own_sensor_over_the_scenarios(tmp_path):
    path = tmp_path / "own.toml"
    path.write_text(
        'name = "s"\n[perception]\nrange_m = 25.0\n[agents]\noracle = "oracle"\n'
        '[agents.narrow]\nmodel = "oracle"\nperception = { fov_deg = 90.0 }\n'
        "detection = { range_bins_m = [0, 10, 25], id = [1.0, 0.8], ood = [0.5, 0.3], "
        "bg = [1.0, 1.0] }\n"
    )
    spec = load_scenario(path)
    plain, narrow = spec.agents["oracle"], spec.agents["narrow"]
    assert plain.perception is None and plain.model.detection is None
    assert narrow.perception.fov_deg == 90.0 and narrow.perception.range_m == 25.0
    assert narrow.model.name == "oracle" and narrow.model.detection_bins_m == (0.0, 10.0, 25.0)
    np.testing.assert_array_equal(narrow.model.matrix, plain.model.matrix)
    wide = path.read_text().replace("fov_deg = 90.0", "fov_deg = 360.0")
    path.write_text(wide)
    assert load_scenario(path).content_hash != spec.content_hash


def test_an_agents_range_bins_must_cover_its_own_sensing_range(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(
        '[agents]\nfar = { model = "oracle", perception = { range_m = 40.0 }, '
        "detection = { range_bins_m = [0, 30], id = [0.9], ood = [0.5], bg = [1.0] } }\n"
    )
    with pytest.raises(ScenarioError, match=r"agents\.far: .*perception\.range_m = 40 m"):
        load_scenario(path)
