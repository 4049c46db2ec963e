"""The JSON Schemas of model and scenario files: shipped as generated, valid draft 7, named by
every shipped file, and held to navsim's own verdict on the whole bad-input corpus."""

import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
from conftest import SCENARIO_CORPUS
from jsonschema import Draft7Validator

from navsim.cli.main import main
from navsim.cli.schema import schema_text
from navsim.perception.files import (
    MODEL_SCHEMA_FILE,
    SCHEMA_DIRECTIVE,
    ModelFileError,
    read_model_file,
    write_model_file,
)
from navsim.perception.library import SHIPPED_DIR
from navsim.study.scenario import SCENARIO_DIR, SCENARIO_SCHEMA_FILE, ScenarioError, load_scenario

MODEL_CORPUS = Path(__file__).parent / "perception" / "corpus"
SCHEMA_FILES = {"model": MODEL_SCHEMA_FILE, "scenario": SCENARIO_SCHEMA_FILE}
SHIPPED_MODELS = sorted(SHIPPED_DIR.glob("*.toml"))
SHIPPED_SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))

# Corpus files that navsim refuses and the schema cannot: what is wrong relates numbers to each
# other, to the file's name or to other files, which JSON Schema does not state. Everything
# else in the corpora the schema refuses too (test below).
BEYOND_A_SCHEMA = {
    "name-mismatch": "the name must equal the file's stem, which the schema does not see",
    "row-sum-0.9": "a row must sum to 1",
    "rows-by-range-sum": "a row must sum to 1",
    "rows-disagree-with-counts": "rows must equal counts / row total",
    "rows-by-range-disagree-with-counts": "rows must equal counts / row total",
    "detection-bins-not-from-zero": "range-bin edges start at 0 (checked with their order)",
    "detection-bins-not-increasing": "range-bin edges must increase",
    "detection-wrong-length": "one probability per bin: the length follows range_bins_m",
    "rows-by-range-bin-count": "one row per bin: the length follows range_bins_m",
    "detection-interval-reversed": "an interval's low must not exceed its high",
    "nan-entry": "TOML writes nan; JSON, and so a JSON Schema, has no NaN",
    "bad_nan": "TOML writes nan; JSON, and so a JSON Schema, has no NaN",
    "bad_baseline": "the baseline must be an agent of the file",
    "bad_compare_to": "compare_to must name agents of the file",
    "bad_unknown_model": "a model name must be a model navsim finds",
    "bad_missing_model_file": "a model path must be a file",
    "bad_bins_short_of_range": "the model's range bins must reach the sensing range",
    "bad_timestep": "physics_timestep_s must divide dt_s",
    "bad_radius_range": "the radius range must have lo <= hi",
    "bad_goal_at_start": "the goal must lie farther than goal_radius_m from the start",
}
NOT_TOML = {"not-toml", "bad_not_toml"}  # neither a schema nor navsim reads past the syntax


def schema_of(kind: str) -> dict:
    return json.loads(SCHEMA_FILES[kind].read_text())


def corpus() -> list[tuple[str, Path]]:
    models = [("model", path) for path in sorted(MODEL_CORPUS.glob("*.toml"))]
    scenarios = [("scenario", path) for path in sorted(SCENARIO_CORPUS.glob("bad_*.toml"))]
    return models + scenarios


def navsim_accepts(kind: str, path: Path) -> bool:
    try:
        read_model_file(path) if kind == "model" else load_scenario(path)
    except (ModelFileError, ScenarioError):
        return False
    return True


@pytest.mark.parametrize("kind", sorted(SCHEMA_FILES))
def test_the_shipped_schema_is_the_generated_one(kind):
    assert SCHEMA_FILES[kind].read_text() == schema_text(kind), (
        f"regenerate: navsim schema {kind} > {SCHEMA_FILES[kind]}"
    )


@pytest.mark.parametrize("kind", sorted(SCHEMA_FILES))
def test_the_schema_is_valid_draft_7(kind, capsys):
    Draft7Validator.check_schema(schema_of(kind))
    assert main(["schema", kind]) == 0
    assert json.loads(capsys.readouterr().out) == schema_of(kind)


def test_an_unknown_kind_is_refused_in_one_line(capsys):
    assert main(["schema", "world"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize(("kind", "path"), corpus(), ids=lambda x: getattr(x, "stem", x))
def test_schema_and_navsim_agree_on_the_bad_input_corpus(kind, path):
    assert not navsim_accepts(kind, path)
    if path.stem in NOT_TOML:
        with pytest.raises(tomllib.TOMLDecodeError):
            tomllib.loads(path.read_text())
        return
    data = tomllib.loads(path.read_text())
    schema_accepts = Draft7Validator(schema_of(kind)).is_valid(data)
    assert schema_accepts == (path.stem in BEYOND_A_SCHEMA), BEYOND_A_SCHEMA.get(path.stem)


def test_every_exception_is_in_the_corpus():
    assert set(BEYOND_A_SCHEMA) | NOT_TOML <= {path.stem for _, path in corpus()}


@pytest.mark.parametrize(
    ("kind", "path"),
    [("model", p) for p in SHIPPED_MODELS]
    + [("scenario", p) for p in SHIPPED_SCENARIOS]
    + [("scenario", SCENARIO_CORPUS / "small.toml")],
    ids=lambda x: getattr(x, "stem", x),
)
def test_schema_and_navsim_accept_every_shipped_file(kind, path):
    assert navsim_accepts(kind, path)
    Draft7Validator(schema_of(kind)).validate(tomllib.loads(path.read_text()))


@pytest.mark.parametrize("path", SHIPPED_MODELS + SHIPPED_SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_file_names_the_shipped_schema(path):
    first = path.read_text().splitlines()[0]
    assert first.startswith(SCHEMA_DIRECTIVE), first
    target = (path.parent / first.removeprefix(SCHEMA_DIRECTIVE)).resolve()
    kind = "model" if path.parent == SHIPPED_DIR else "scenario"
    assert target == SCHEMA_FILES[kind].resolve()


def test_a_written_model_file_names_the_installed_schema(tmp_path):
    source = (SHIPPED_DIR / "oracle.toml").read_text()
    text = source.split("\n", 1)[1]  # without its directive
    out = tmp_path / "deep" / "oracle.toml"
    out.parent.mkdir()
    write_model_file(out, text)
    first = out.read_text().splitlines()[0]
    assert (out.parent / first.removeprefix(SCHEMA_DIRECTIVE)).resolve() == MODEL_SCHEMA_FILE
    assert out.read_text().count(SCHEMA_DIRECTIVE) == 1


TAPLO = shutil.which("taplo")


@pytest.mark.skipif(TAPLO is None, reason="taplo is not installed (pip install taplo)")
def test_taplo_checks_the_shipped_files_with_their_directives(tmp_path):
    files = [str(p) for p in SHIPPED_MODELS + SHIPPED_SCENARIOS]
    done = subprocess.run([TAPLO, "check", *files], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # and it does check: a copy with a value outside its range, naming a copy of the schema
    shutil.copy(SCENARIO_SCHEMA_FILE, tmp_path / "scenario.schema.json")
    text = (SCENARIO_DIR / "paper.toml").read_text().split("\n", 1)[1]
    bad = tmp_path / "paper.toml"
    bad.write_text("#:schema ./scenario.schema.json\n" + text.replace("seeds = 40", "seeds = 0"))
    done = subprocess.run([TAPLO, "check", str(bad)], capture_output=True, text=True)
    assert done.returncode != 0 and "0 is less than the minimum of 1" in done.stderr, done.stderr
