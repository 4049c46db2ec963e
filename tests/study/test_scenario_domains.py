"""Every scenario field has a domain: a file with a value inside it loads (and a few fly without
a warning), one with a value outside it is refused in one line that names the file and field."""

import dataclasses
import json
import math
import typing
import warnings
from pathlib import Path

import pytest
from conftest import SCENARIO_CORPUS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from navsim.cli.main import main
from navsim.config import (
    INTEGRATORS,
    MAX_COUNT,
    MAX_SPEED_MPS,
    MIN_DRONE_RADIUS_M,
    MIN_HEADING_SPEED_MPS,
    RANGE_TO,
    ZONE_CONVENTIONS,
    PlannerConfig,
    Scenario,
    ScoringConfig,
    WorldConfig,
)
from navsim.episode import run_episode
from navsim.study.scenario import SECTIONS, ScenarioError, load_scenario
from navsim.world import generate_world

SETTINGS = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
FINITE = {"allow_nan": False, "allow_infinity": False}
START, GOAL = WorldConfig().start_m, WorldConfig().goal_m


def positive(high: float | None = None) -> st.SearchStrategy:
    return st.floats(min_value=0.0, max_value=high, exclude_min=True, **FINITE)


def at_least(low: float) -> st.SearchStrategy:
    return st.floats(min_value=low, **FINITE)


def point_away_from(other: tuple) -> st.SearchStrategy:
    """A point the default drone (0.25 m) fits at, farther than the goal radius from ``other``."""
    axes = [st.floats(0.25, side - 0.25) for side in WorldConfig().size_m]
    return st.tuples(*axes).filter(lambda p: math.dist(p, other) > 2.0).map(list)


# field -> TOML values inside its domain, every other field at its default (an 80 x 80 x 24 m
# world, start and goal 2 m from a face, a 0.25 m drone, 2 m cells, fine lattices 1 and 0.5 m,
# 0.2 s steps of 0.02 s physics, a 120 s limit)
INSIDE = {
    "world.size_m": st.tuples(at_least(78.25), at_least(40.25), at_least(12.25)).map(list),
    "world.start_m": point_away_from(GOAL),
    "world.goal_m": point_away_from(START),
    "world.goal_radius_m": st.floats(0.0, 76.0, exclude_min=True, exclude_max=True),
    "world.radius_range_m": st.lists(
        st.floats(0.0, 12.0, exclude_min=True, exclude_max=True), min_size=2, max_size=2
    ).map(sorted),
    "world.max_redraws": st.integers(1, MAX_COUNT),
    "world.objects_scale": st.floats(0.0, 1e6, exclude_min=True),
    "drone.dt_s": st.integers(1, 5000).map(lambda k: k * 0.02),
    "drone.max_accel_mps2": positive(),
    "drone.max_speed_mps": positive(MAX_SPEED_MPS),
    "drone.radius_m": st.floats(MIN_DRONE_RADIUS_M, 2.0),
    "drone.physics_timestep_s": st.integers(1, 10**6).map(lambda k: 0.2 / k),
    "drone.integrator": st.sampled_from(INTEGRATORS),
    "perception.range_m": positive(),
    "perception.redraw_distance_m": positive(),
    "perception.redraw_angle_deg": st.floats(0.0, 180.0, exclude_min=True),
    "perception.remember_out_of_range": st.booleans(),
    "perception.fov_deg": st.floats(0.0, 360.0, exclude_min=True),
    "perception.occlusion": st.booleans(),
    "perception.redraw_keep_probability": st.floats(0.0, 1.0),
    "perception.heading_min_speed_mps": at_least(MIN_HEADING_SPEED_MPS),
    "perception.range_to": st.sampled_from(RANGE_TO),
    "planner.cell_m": st.floats(1.0, 24.0, exclude_min=True),
    "planner.max_expansions": st.integers(0, MAX_COUNT),
    "planner.lookahead_m": positive(),
    "planner.corner_speed_mps": positive(),
    "planner.speed_gain": st.floats(0.0, 1.0, exclude_min=True),
    "planner.escape_weight": at_least(1.0),
    "planner.body_allowance_m": at_least(0.0),
    "planner.fine_cells_m": st.lists(
        st.floats(0.0, 2.0, exclude_min=True, exclude_max=True), max_size=4, unique=True
    ).map(lambda cells: sorted(cells, reverse=True)),
    "scoring.zone_id_m": at_least(0.0),
    "scoring.zone_ood_m": at_least(0.0),
    "scoring.time_limit_s": at_least(0.2),
    "scoring.zone_to": st.sampled_from(ZONE_CONVENTIONS),
    "scoring.feasibility_margin_m": at_least(0.0),
    "scoring.no_progress_s": positive(),
    "scoring.no_progress_m": at_least(0.0),
}

# fields whose values inside the domain also fly (2 s, N = 3); the zones and the world's size
# are left out: a zone no draw clears is refused by the world (see below), not by the file
FLY = (
    "drone.max_accel_mps2", "drone.max_speed_mps", "drone.radius_m", "drone.integrator",
    "perception.range_m", "perception.fov_deg", "perception.occlusion", "perception.range_to",
    "perception.redraw_keep_probability", "planner.cell_m", "planner.lookahead_m",
    "planner.corner_speed_mps", "planner.speed_gain", "planner.escape_weight",
    "planner.body_allowance_m", "planner.fine_cells_m", "world.radius_range_m",
    "world.goal_radius_m",
)  # fmt: skip

INF = math.inf
BAD_NUMBERS = (INF, -INF, math.nan, "1.0", True)
# values outside each field's own domain besides the wrong types and non-finite numbers that
# every field of its type gets (``outside``)
OUTSIDE = {
    "world.size_m": ([0.0, 80.0, 24.0], [-80.0, 80.0, 24.0]),
    "world.start_m": ([0.0, 40.0, 12.0], [2.0, 40.0, 24.0], [-1.0, 40.0, 12.0]),
    "world.goal_m": ([80.0, 40.0, 12.0], [78.0, 40.0, 23.9]),
    "world.goal_radius_m": (0.0, -1.0),
    "world.radius_range_m": ([0.0, 1.0], [1.5, 0.5], [0.5, 1e4], [0.5, 12.0]),
    "world.max_redraws": (0, -1),
    "world.objects_scale": (0.0, -2.0),
    "drone.dt_s": (0.0, -0.2),
    "drone.max_accel_mps2": (0.0, -2.5),
    "drone.max_speed_mps": (0.0, -4.0, 3e8, 1e300),
    "drone.radius_m": (0.0, -0.25, 0.0009, 12.0),
    "drone.physics_timestep_s": (0.0, -0.02, 0.03),
    "drone.integrator": ("verlet",),
    "perception.range_to": ("edge",),
    "perception.range_m": (0.0, -30.0),
    "perception.redraw_distance_m": (0.0, -5.0),
    "perception.redraw_angle_deg": (0.0, -25.0, 180.5),
    "perception.remember_out_of_range": (),
    "perception.fov_deg": (0.0, 361.0),
    "perception.occlusion": (),
    "perception.redraw_keep_probability": (-0.1, 1.1),
    "perception.heading_min_speed_mps": (0.0, 0.0009, -1.0),
    "planner.cell_m": (0.0, -2.0, 25.0),
    "planner.max_expansions": (-1,),
    "planner.lookahead_m": (0.0, -1.5),
    "planner.corner_speed_mps": (0.0, -1.0),
    "planner.speed_gain": (0.0, 1.5),
    "planner.escape_weight": (0.5, 0.0),
    "planner.body_allowance_m": (-0.1,),
    "planner.fine_cells_m": ([2.0], [0.5, 1.0], [0.0], [-0.5]),
    "scoring.zone_id_m": (-1.0,),
    "scoring.zone_ood_m": (-12.0,),
    "scoring.time_limit_s": (0.0, -1.0, 0.1),
    "scoring.zone_to": ("skin",),
    "scoring.feasibility_margin_m": (-0.5,),
    "scoring.no_progress_s": (0.0, -60.0),
    "scoring.no_progress_m": (-0.5,),
}


def every_field() -> list[tuple[str, dataclasses.Field, object]]:
    """(section.field, the field, its type hint) for every field of every scenario section."""
    found = []
    for section, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            found.append((f"{section}.{f.name}", f, hints[f.name]))
    return found


FIELDS = {key: (f, hint) for key, f, hint in every_field()}


def outside(key: str) -> list[object]:
    """The wrong types and non-finite numbers for the field's type, then its own cases."""
    f, hint = FIELDS[key]
    if hint is float:
        generic = list(BAD_NUMBERS)
    elif hint is int:
        generic = [True, "1", 1.5, MAX_COUNT + 1]
    elif hint is bool:
        generic = [1, "yes"]
    elif hint is str:
        generic = [1, True]
    elif typing.get_args(hint)[-1] is Ellipsis:
        generic = [[bad] for bad in BAD_NUMBERS] + ["1.0"]
    else:
        default = list(f.default)
        generic = [[bad, *default[1:]] for bad in BAD_NUMBERS] + [default[:-1], "1.0"]
    return generic + list(OUTSIDE[key])


def toml(value: object) -> str:
    """``value`` written as a TOML value (inf, -inf and nan as TOML spells them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(toml(v) for v in value) + "]"


def write(folder: Path, key: str, value: object, extra: str = "") -> Path:
    """A scenario with only ``key`` set (and ``extra`` lines) and the oracle as its agent."""
    section, name = key.split(".")
    path = folder / "s.toml"
    path.write_text(f'[agents]\noracle = "oracle"\n{extra}[{section}]\n{name} = {toml(value)}\n')
    return path


def test_every_field_has_a_domain_in_these_tests():
    assert set(INSIDE) == set(FIELDS) == set(OUTSIDE)
    assert set(FLY) <= set(FIELDS)


@pytest.mark.parametrize("key", sorted(INSIDE))
@SETTINGS
@given(data=st.data())
def test_a_value_inside_the_domain_loads(key, data, tmp_path):
    value = data.draw(INSIDE[key], label=key)
    spec = load_scenario(write(tmp_path, key, value))
    section, name = key.split(".")
    loaded = getattr(getattr(spec.scenario, section), name)
    assert loaded == (tuple(value) if isinstance(value, list) else value)


@pytest.mark.parametrize("key", FLY)
@SETTINGS
@given(data=st.data())
def test_a_value_inside_the_domain_flies_without_a_warning(key, data, tmp_path):
    value = data.draw(INSIDE[key], label=key)
    extra = "" if key.startswith("scoring.") else "[scoring]\ntime_limit_s = 2.0\n"
    spec = load_scenario(write(tmp_path, key, value, extra))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = run_episode(spec.scenario, spec.agents["oracle"], n_objects=3, seed=0)
    assert result.outcome in ("goal", "collision", "timeout", "stuck"), result.outcome
    assert 0 <= result.time_s <= 2.0


@pytest.mark.parametrize(
    ("key", "value"), [(key, value) for key in sorted(FIELDS) for value in outside(key)]
)
def test_a_value_outside_the_domain_is_refused_in_one_line_naming_file_and_field(
    key, value, tmp_path
):
    path = write(tmp_path, key, value)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message
    # a list field may be named at the entry that is outside: world.size_m[0]
    assert message.startswith((f"{path}: {key}: ", f"{path}: {key}[")), message


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("drone.dt_s", INF, "drone.dt_s: inf, expected a number, positive and finite"),
        ("world.size_m", [INF, 80.0, 24.0], "inf, expected a number, positive and finite"),
        ("drone.max_speed_mps", INF, "inf, expected a number, positive and at most the speed"),
        ("perception.range_m", INF, "inf, expected a number, positive and finite"),
        ("planner.escape_weight", INF, "inf, expected a number, >= 1 and finite"),
        ("planner.lookahead_m", INF, "inf, expected a number, positive and finite"),
        ("planner.corner_speed_mps", INF, "inf, expected a number, positive and finite"),
        ("planner.cell_m", INF, "inf, expected a number, positive and finite"),
        ("planner.cell_m", 25.0, "no larger than the smallest side of world.size_m (24 m)"),
        ("scoring.time_limit_s", 0.1, "at least one control step, drone.dt_s = 0.2 s"),
        ("world.start_m", [0.0, 0.0, 0.0], "at least drone.radius_m = 0.25 m inside every face"),
        ("drone.radius_m", 12.0, "less than half the smallest side of world.size_m (12 m)"),
        ("world.radius_range_m", [0.5, 1e4], "largest object fits in the volume (2 * hi below"),
        ("scoring.zone_ood_m", INF, "inf, expected a number, >= 0 and finite"),
        ("drone.dt_s", 10**400, "000..., expected a number, positive and finite"),
        ("world.max_redraws", 2**63, f"an integer from 1 to {MAX_COUNT}"),
    ],
)
def test_each_known_defect_is_refused_with_its_domain(key, value, words, tmp_path):
    path = write(tmp_path, key, value)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert message.startswith((f"{path}: {key}: ", f"{path}: {key}[")), message
    assert words in message, message


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: Scenario(planner=PlannerConfig(cell_m=30.0)), "planner.cell_m"),
        (lambda: Scenario(drone=dataclasses.replace(Scenario().drone, radius_m=2.5)), "start_m"),
        (lambda: Scenario(scoring=ScoringConfig(time_limit_s=0.1)), "scoring.time_limit_s"),
        (lambda: Scenario(name="../../escaped"), "name must be"),
        (lambda: WorldConfig(radius_range_m=(0.5, 12.0)), "world.radius_range_m"),
        (lambda: PlannerConfig(cell_m=INF), "planner.cell_m"),
    ],
)
def test_the_domains_hold_for_configs_built_in_python(make, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def test_a_binary_file_is_refused_in_one_line(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: cannot read: not UTF-8 text"


@pytest.mark.parametrize("name", ["../../escaped", "/absolute", "a/b", "a\\b", ".hidden", ""])
def test_a_scenario_name_is_a_name(name, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(f'name = {json.dumps(name)}\n[agents]\noracle = "oracle"\n')
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value).startswith(f"{path}: name: ") and repr(name) in str(caught.value)


def test_names_of_letters_digits_dots_dashes_and_underscores_load(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "paper-v2.1_b"\n[agents]\noracle = "oracle"\n"mine_2.b-c" = "oracle"\n')
    spec = load_scenario(path)
    assert spec.scenario.name == "paper-v2.1_b" and list(spec.agents) == ["oracle", "mine_2.b-c"]


def test_a_file_stem_that_is_no_name_is_refused_as_the_name(tmp_path):
    path = tmp_path / ".hidden.toml"
    path.write_text('[agents]\noracle = "oracle"\n')
    with pytest.raises(ScenarioError, match=r"name: .*'\.hidden' \(the file's stem"):
        load_scenario(path)


@pytest.mark.parametrize("key", ['"a,b"', '"a/b"', '"../x"', '".x"', '"a b"'])
def test_an_agent_key_is_a_name(key, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(f'[agents]\noracle = "oracle"\n{key} = "oracle"\n')
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    name = json.loads(key)
    assert message.startswith(f"{path}: agents.{name}: {name!r}, expected an agent's name: ")
    assert "\n" not in message


# a 10 m cube, start and goal 3 m apart about its centre: no point of it lies farther than
# sqrt(3^2 + 5^2 + 5^2) = 7.68 m from both (where the plane between them meets an edge)
CUBE = {"size_m": (10.0, 10.0, 10.0), "start_m": (2.0, 5.0, 5.0), "goal_m": (8.0, 5.0, 5.0)}
ROOM_M = math.sqrt(59.0)


def test_a_keep_out_no_point_of_the_world_clears_names_its_parameters_at_once(monkeypatch):
    import navsim.world

    def no_draws(*args):
        raise AssertionError("drew objects for a world that no draw can clear")

    monkeypatch.setattr(navsim.world, "_place", no_draws)  # whatever world.max_redraws allows
    config = WorldConfig(**CUBE, radius_range_m=(0.5, 0.6), max_redraws=MAX_COUNT)
    scoring = ScoringConfig(zone_ood_m=ROOM_M - 0.5 + 0.01)  # the smallest object just too big
    with pytest.raises(ValueError) as caught:
        generate_world(config, scoring, 2, seed=0)
    message = str(caught.value)
    assert message.startswith("object 1 (ood) could not be placed clear of the start and goal:")
    assert f"exceeds {ROOM_M:g} m" in message and "\n" not in message
    for field in ("scoring.zone_ood_m", "world.radius_range_m", "world.size_m"):
        assert field in message


def test_a_keep_out_just_inside_the_room_is_placed():
    # about 1 draw in 4000 clears a keep-out 0.3 m short of the room
    config = WorldConfig(**CUBE, radius_range_m=(0.5, 0.5), max_redraws=10**5)
    world = generate_world(config, ScoringConfig(zone_ood_m=ROOM_M - 0.5 - 0.3), 2, seed=0)
    assert world.n_objects == 2


def test_a_draw_budget_that_runs_out_names_world_max_redraws():
    with pytest.raises(ValueError) as caught:
        generate_world(WorldConfig(max_redraws=1), ScoringConfig(), 30, seed=0)
    message = str(caught.value)
    assert " could not be placed clear of the start and goal in 1 draws (world.max_redraws)" in (
        message
    )
    assert "\n" not in message


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[world]\nmax_redraws = 1\n", "world.max_redraws"),
        ("[scoring]\nzone_ood_m = 1000.0\n", "scoring.zone_ood_m"),
    ],
)
def test_run_refuses_a_world_that_cannot_be_drawn_in_one_line(text, field, tmp_path, capsys):
    path = tmp_path / "crowded.toml"
    path.write_text('[agents]\noracle = "oracle"\n' + text)
    assert main(["run", "--scenario", str(path), "--objects", "30"]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith(f"navsim run: {path}: object ") and field in line
    assert captured.out == ""


def test_the_failing_corpus_scenario_still_loads_and_flies_without_objects():
    spec = load_scenario(SCENARIO_CORPUS / "failing.toml")
    assert run_episode(spec.scenario, spec.agents["oracle"], n_objects=0, seed=0).outcome == "goal"
