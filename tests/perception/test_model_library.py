import os
import tomllib

import numpy as np
import pytest

from navsim.agents import resolve_agent
from navsim.cli.main import main
from navsim.perception import library
from navsim.perception.files import read_model_file
from navsim.perception.library import SHIPPED_DIR, catalogue, resolve_model
from navsim.perception.model import class_recall, macro_f1, oracle, three_way, two_class

SHIPPED = ["binary-t025", "binary-t075", "frcnn-aot-m0", "frcnn-aot-m1", "oracle"] + [
    "yolov8-aot-m0",
    "yolov8-aot-m1",
]
COLLAPSED = [f"{name}-collapsed" for name in ("yolov8-aot-m0", "yolov8-aot-m1")] + [
    f"{name}-collapsed" for name in ("frcnn-aot-m0", "frcnn-aot-m1")
]  # the same-detector two-class baselines (navsim perception collapse)
SHIPPED = sorted(SHIPPED + COLLAPSED)

# tab:conffull of the paper (AOT-C -> RF, fitted rule), typed here a second time, independently of
# the shipped files: (detector, head) -> rows id, ood, bg over predicted id, ood, bg, then the
# table's ood-recall column.
TAB_CONFFULL = {
    "yolov8-aot-m0": (
        "YOLOv8",
        "M0",
        [[0.915, 0.031, 0.054], [0.789, 0.077, 0.134], [0.294, 0.143, 0.564]],
        0.077,
    ),
    "yolov8-aot-m1": (
        "YOLOv8",
        "M1",
        [[0.323, 0.670, 0.007], [0.104, 0.875, 0.020], [0.000, 0.730, 0.270]],
        0.875,
    ),
    "frcnn-aot-m0": (
        "Faster R-CNN",
        "M0",
        [[0.975, 0.004, 0.021], [0.789, 0.036, 0.175], [0.108, 0.056, 0.836]],
        0.036,
    ),
    "frcnn-aot-m1": (
        "Faster R-CNN",
        "M1",
        [[0.845, 0.152, 0.003], [0.509, 0.473, 0.018], [0.037, 0.394, 0.569]],
        0.473,
    ),
}


def test_shipped_library_is_exactly_the_issue_list():
    assert sorted(p.stem for p in SHIPPED_DIR.glob("*.toml")) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_file_loads_and_validates(name, capsys):
    path = SHIPPED_DIR / f"{name}.toml"
    loaded = read_model_file(path)
    assert loaded.model.name == name
    assert main(["perception", "validate", str(path)]) == 0
    assert capsys.readouterr().out.startswith(f"{path}: ok (")


@pytest.mark.parametrize("name", sorted(TAB_CONFFULL))
def test_published_numbers_are_the_papers_table(name):
    detector, head, rows, ood_recall = TAB_CONFFULL[name]
    path = SHIPPED_DIR / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    assert [raw["rows"][c] for c in ("id", "ood", "bg")] == rows
    assert raw["labels"] == ["id", "ood", "bg"]
    assert raw["rows"]["ood"][1] == ood_recall
    provenance = raw["provenance"]
    assert provenance["kind"] == "published"
    assert provenance["table"] == "tab:conffull"
    for word in ("AOT-C -> RF", detector, head, "fitted rule"):
        assert word in provenance["cell"]
    model = read_model_file(path).model
    np.testing.assert_allclose(model.matrix, np.array(rows) / np.sum(rows, axis=1, keepdims=True))
    assert model.clearance_m == (3.0, 12.0, None)


@pytest.mark.parametrize("name", ["binary-t025", "binary-t075"])
def test_threshold_models_are_labelled_assumptions_with_reasoning(name):
    path = SHIPPED_DIR / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    assert raw["provenance"]["kind"] == "assumption"
    assert len(raw["provenance"]["reasoning"]) > 200
    assert "ASSUMPTION" in path.read_text().splitlines()[1]  # under the #:schema line
    model = read_model_file(path).model
    assert model.labels == ("object", "none")
    assert model.clearance_m == (12.0, None)
    assert model.provenance.startswith("assumption: ")


def test_threshold_models_follow_the_papers_description():
    low, high = resolve_model("binary-t025"), resolve_model("binary-t075")
    p_object = {
        m.name: dict(zip(("id", "ood", "bg"), m.matrix[:, 0], strict=True)) for m in (low, high)
    }
    # a low threshold lets background clutter through as objects
    assert p_object["binary-t025"]["bg"] > 0.5 > p_object["binary-t075"]["bg"]
    # a high threshold drops faint objects, unknown ones most
    dropped = {c: 1 - p_object["binary-t075"][c] for c in ("id", "ood")}
    assert dropped["ood"] > dropped["id"] > 1 - p_object["binary-t025"]["id"]


def test_oracle_file_matches_the_builtin():
    from_file, builtin = resolve_model("oracle"), oracle()
    np.testing.assert_array_equal(from_file.matrix, builtin.matrix)
    assert from_file.labels == builtin.labels
    assert from_file.clearance_m == builtin.clearance_m
    assert from_file.provenance == builtin.provenance
    assert from_file.description == builtin.description


def test_oracle_works_without_the_shipped_files(tmp_path, monkeypatch):
    monkeypatch.setattr(library, "SHIPPED_DIR", tmp_path / "absent")
    monkeypatch.setenv(library.USER_MODELS_ENV, str(tmp_path / "none"))
    agent = resolve_agent("oracle")
    assert agent.name == "oracle"
    np.testing.assert_array_equal(agent.model.matrix, np.eye(3))


def test_agents_by_name_and_by_path():
    by_name = resolve_agent("yolov8-aot-m1")
    by_path = resolve_agent(str(SHIPPED_DIR / "yolov8-aot-m1.toml"))
    assert by_name.name == by_path.name == "yolov8-aot-m1"
    np.testing.assert_array_equal(by_name.model.matrix, by_path.model.matrix)


def test_unknown_agent_lists_the_known_names():
    with pytest.raises(ValueError, match="unknown agent 'yolov9'") as info:
        resolve_agent("yolov9")
    for name in SHIPPED:
        assert name in str(info.value)


def user_model(folder, name, matrix=((0.9, 0.1), (0.6, 0.4), (0.3, 0.7))):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.toml").write_text(
        f'name = "{name}"\ndescription = "a user model"\nlabels = ["object", "none"]\n'
        '[provenance]\nkind = "assumption"\nreasoning = "test"\n'
        f"[rows]\nid = {list(matrix[0])}\nood = {list(matrix[1])}\nbg = {list(matrix[2])}\n"
        '[clearance_m]\nobject = 12\nnone = "traversable"\n'
    )
    return folder / f"{name}.toml"


def test_user_models_come_from_navsim_models(tmp_path, monkeypatch, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    user_model(first, "mine")
    user_model(second, "theirs")
    monkeypatch.setenv(library.USER_MODELS_ENV, f"{first}{os.pathsep}{second}")
    assert resolve_agent("mine").model.row("ood").tolist() == [0.6, 0.4]
    assert resolve_agent("theirs").name == "theirs"
    assert main(["perception", "list"]) == 0
    out = capsys.readouterr().out
    assert f"user models ({library.USER_MODELS_ENV}={first}{os.pathsep}{second}):" in out
    assert "  mine " in out and "  theirs " in out and "  yolov8-aot-m1 " in out


def test_default_user_folder_is_models_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv(library.USER_MODELS_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    user_model(tmp_path / "models", "local")
    assert resolve_model("local").name == "local"


def test_a_user_file_cannot_shadow_a_shipped_name(tmp_path, monkeypatch, capsys):
    user_model(tmp_path, "oracle")
    monkeypatch.setenv(library.USER_MODELS_ENV, str(tmp_path))
    assert resolve_model("oracle").labels == ("id", "ood", "bg")
    shadowed = [e for e in catalogue() if e.origin == "user"]
    assert [(e.name, e.shadowed_by) for e in shadowed] == [("oracle", "shipped")]
    assert resolve_model(str(tmp_path / "oracle.toml")).labels == ("object", "none")
    main(["perception", "list"])
    assert "[shadowed by the shipped model: use its path]" in capsys.readouterr().out


def test_list_marks_an_invalid_user_file_and_still_lists(tmp_path, monkeypatch, capsys):
    path = user_model(tmp_path, "broken", matrix=((0.9, 0.2), (0.6, 0.4), (0.3, 0.7)))
    monkeypatch.setenv(library.USER_MODELS_ENV, str(tmp_path))
    assert main(["perception", "list"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "broken" in x)
    assert "INVALID: rows.id: row sums to 1.1" in line
    with pytest.raises(ValueError, match=f"{path}: rows.id"):
        resolve_agent("broken")


def test_recall_and_macro_f1_by_hand():
    model = three_way("m", [[1, 0, 0], [0, 1, 0], [0, 1, 0]])
    np.testing.assert_allclose(class_recall(model), [1, 1, 0])
    # id: F1 1; ood: precision 1/2, recall 1 -> 2/3; bg: 0
    assert macro_f1(model) == pytest.approx((1 + 2 / 3 + 0) / 3)
    assert macro_f1(oracle()) == 1.0
    binary = two_class("b", [[1, 0], [0.5, 0.5], [0.5, 0.5]])
    np.testing.assert_allclose(class_recall(binary), [1, 0.5, 0.5])
    # object: hits 1.5/3, predicted 2/3, true 2/3 -> p = r = 0.75; none: p 0.5/1, r 0.5
    assert macro_f1(binary) == pytest.approx((0.75 + 0.5) / 2)


def test_show_prints_matrix_sums_recall_f1_and_policy(capsys):
    assert main(["perception", "show", "yolov8-aot-m1"]) == 0
    out = capsys.readouterr().out
    assert "note: rows renormalized to sum to 1 (ood summed to 0.999 as written)" in out
    assert "tab:conffull" in out
    ood_line = next(line for line in out.splitlines() if line.strip().startswith("ood "))
    assert ood_line.split() == ["ood", "0.104", "0.876", "0.020", "0.876", "0.999"]
    assert f"macro-F1 at equal class shares: {macro_f1(resolve_model('yolov8-aot-m1')):.3f}" in out
    assert "policy: id 3 m, ood 12 m, bg traversable" in out


def test_show_unknown_name_is_a_usage_error(capsys):
    assert main(["perception", "show", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown perception model 'nope'" in err
