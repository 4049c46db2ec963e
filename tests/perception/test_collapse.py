"""`navsim perception collapse`: the same detector without its background/unknown split."""

import hashlib
import tomllib

import numpy as np
import pytest

from navsim.cli.main import main
from navsim.perception.collapse import collapse
from navsim.perception.files import MODEL_SCHEMA_FILE, read_model_file
from navsim.perception.library import SHIPPED_DIR
from navsim.perception.model import three_way, two_class

HEADS = ["yolov8-aot-m0", "yolov8-aot-m1", "frcnn-aot-m0", "frcnn-aot-m1"]

# a hand-written three-way model with its columns out of the usual order (bg, id, ood), raw
# counts, a Dirichlet rule and a non-paper policy
HAND = """
name = "hand"
description = "hand-written test model"
labels = ["bg", "id", "ood"]
sample = "dirichlet"
prior = 0.5

[provenance]
kind = "assumption"
reasoning = "numbers chosen for a test"

[counts]
id = [2, 7, 1]
ood = [3, 1, 6]
bg = [10, 4, 6]

[clearance_m]
bg = "traversable"
id = 2.0
ood = 9.0
"""


@pytest.fixture
def hand(tmp_path):
    path = tmp_path / "hand.toml"
    path.write_text(HAND)
    return path


def run(*argv):
    return main(["perception", "collapse", *map(str, argv)])


def test_collapse_of_a_hand_written_matrix(hand, tmp_path, capsys):
    out = tmp_path / "hand-2.toml"
    assert run(hand, "--out", out) == 0
    assert "wrote" in capsys.readouterr().out
    loaded = read_model_file(out)
    model = loaded.model
    assert model.name == "hand-2" and model.labels == ("object", "none")
    # object = id + ood, none = bg, per true class: id 7+1 | 2, ood 1+6 | 3, bg 4+6 | 10
    np.testing.assert_array_equal(model.counts, [[8, 2], [7, 3], [10, 10]])
    np.testing.assert_allclose(model.matrix, [[0.8, 0.2], [0.7, 0.3], [0.5, 0.5]], atol=1e-12)
    assert model.clearance_m == (12.0, None)  # the paper's class-agnostic standoff
    assert (model.sample, model.prior) == ("dirichlet", 0.5)  # the source's rule and prior
    provenance = loaded.provenance
    assert provenance["kind"] == "derived" and provenance["source_model"] == "hand"
    assert "object = id + ood, none = bg" in provenance["rule"]
    assert "12 m" in provenance["rule"]
    assert provenance["source_sha256"] == hashlib.sha256(hand.read_bytes()).hexdigest()
    assert provenance["source_provenance"] == "assumption: numbers chosen for a test"
    assert model.provenance.startswith("derived from hand: labels merged")
    assert main(["perception", "validate", str(out)]) == 0


@pytest.mark.parametrize(("choice", "metres"), [("source-ood", 9.0), ("source-id", 2.0),
                                                ("7.5", 7.5), ("two-class", 12.0)])  # fmt: skip
def test_both_clearance_options_and_metres(hand, tmp_path, choice, metres):
    out = tmp_path / "c.toml"
    assert run(hand, "--out", out, "--object-clearance", choice) == 0
    loaded = read_model_file(out)
    assert loaded.model.clearance_m == (metres, None)
    assert f"object {metres:g} m" in loaded.provenance["rule"]


def test_collapse_in_memory_equals_the_summed_columns():
    rng = np.random.default_rng(11)
    for _ in range(50):
        matrix = rng.dirichlet(np.ones(3), size=3)
        collapsed = collapse(three_way("m", matrix), name="m-two")
        np.testing.assert_allclose(collapsed.matrix[:, 0], matrix[:, 0] + matrix[:, 1], atol=1e-11)
        np.testing.assert_allclose(collapsed.matrix[:, 1], matrix[:, 2], atol=1e-11)
        assert collapsed.counts is None and collapsed.sample == "fixed"


@pytest.mark.parametrize("head", HEADS)
def test_shipped_collapses_are_what_the_command_makes_today(head, tmp_path, capsys):
    shipped = SHIPPED_DIR / f"{head}-collapsed.toml"
    out = tmp_path / shipped.name
    assert run(head, "--out", out) == 0
    # regenerate with the same command; the first line names the installed model schema,
    # relative to where the file is written
    directive, text = out.read_text().split("\n", 1)
    assert text == shipped.read_text().split("\n", 1)[1]
    assert (out.parent / directive.removeprefix("#:schema ")).resolve() == MODEL_SCHEMA_FILE
    source = read_model_file(SHIPPED_DIR / f"{head}.toml").model
    model = read_model_file(shipped).model
    np.testing.assert_allclose(model.matrix[:, 0], source.matrix[:, 0] + source.matrix[:, 1])
    np.testing.assert_allclose(model.matrix[:, 1], source.matrix[:, 2])
    assert model.clearance_m == (12.0, None)
    raw = tomllib.loads(shipped.read_text())
    assert raw["provenance"]["source_model"] == head
    assert "tab:conffull" in raw["provenance"]["source_provenance"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["binary-t025", "--out", "{tmp}/x.toml"], "expected a three-way model"),
        (["oracle", "--out", "{tmp}/x.txt"], "--out"),
        (["oracle", "--out", "{tmp}/nofolder/x.toml"], "does not exist"),
        (["oracle", "--out", "{tmp}/x.toml", "--name", "y"], "--name"),
        (["oracle", "--out", "{tmp}/x.toml", "--object-clearance", "-1"], "--object-clearance"),
        (["oracle", "--out", "{tmp}/x.toml", "--object-clearance", "wide"], "--object-clearance"),
        (["nosuchmodel", "--out", "{tmp}/x.toml"], "unknown perception model"),
        (["{hand}", "--out", "{tmp}/x.toml", "--object-clearance", "source-bg"], "clearance"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(hand, tmp_path, capsys, argv, needle):
    before = set(tmp_path.iterdir())
    argv = [a.format(tmp=tmp_path, hand=hand) for a in argv]
    assert main(["perception", "collapse", *argv]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], captured.err
    assert captured.out == "" and set(tmp_path.iterdir()) == before


def test_an_existing_file_needs_force(hand, tmp_path, capsys):
    out = tmp_path / "x.toml"
    out.write_text("keep")
    assert run(hand, "--out", out) == 2
    assert out.read_text() == "keep" and "exists" in capsys.readouterr().err
    assert run(hand, "--out", out, "--force") == 0
    assert read_model_file(out).model.labels == ("object", "none")


def test_a_two_class_model_is_refused_in_memory():
    model = two_class("b", np.array([[0.9, 0.1], [0.8, 0.2], [0.3, 0.7]]))
    with pytest.raises(ValueError, match="three-way"):
        collapse(model, name="b2")


def test_derived_provenance_needs_its_keys(tmp_path):
    text = HAND.replace('kind = "assumption"\nreasoning = "numbers chosen for a test"',
                        'kind = "derived"\nrule = "r"')  # fmt: skip
    path = tmp_path / "hand.toml"
    path.write_text(text)
    assert main(["perception", "validate", str(path)]) == 2
    path.write_text(text.replace('rule = "r"', 'rule = "r"\nsource_model = "m"\ncolour = "x"'))
    expected = "provenance.colour: unknown key, expected one of kind, source_model, rule"
    with pytest.raises(ValueError, match=expected):
        read_model_file(path)
    path.write_text(text.replace('rule = "r"', 'rule = "r"\nsource_model = "m"'))
    assert read_model_file(path).model.provenance == "derived from m: r"
