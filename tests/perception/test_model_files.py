import dataclasses
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navsim.cli.main import main
from navsim.perception.files import (
    ModelFileError,
    format_model_file,
    parse_model_text,
    read_model_file,
    write_model_file,
)
from navsim.perception.library import SHIPPED_DIR
from navsim.perception.model import PerceptionModel, three_way, two_class

CORPUS = Path(__file__).parent / "corpus"

# file stem -> (field named by the first message, number of messages)
MALFORMED = {
    "missing-row": ("rows.bg", 1),
    "negative-entry": ("rows.ood[ood]", 1),
    "row-sum-0.9": ("rows.ood", 1),
    "nan-entry": ("rows.ood[id]", 1),
    "unknown-key": ("colour", 1),
    "unknown-label": ("labels", 1),
    "unknown-clearance-label": ("clearance_m.unknown", 1),
    "clearance-negative": ("clearance_m.id", 1),
    "clearance-typo": ("clearance_m.bg", 1),
    "missing-clearance": ("clearance_m.bg", 1),
    "empty": ("file", 1),
    "comments-only": ("file", 1),
    "not-toml": ("TOML syntax", 1),
    "dirichlet-without-counts": ("sample", 1),
    "prior-without-dirichlet": ("prior", 1),
    "count-not-whole": ("counts.id[ood]", 1),
    "zero-count-row": ("counts.bg", 1),
    "rows-disagree-with-counts": ("rows.id[id]", 2),
    "wrong-length": ("rows.id", 1),
    "boolean-entry": ("rows.id[id]", 1),
    "assumption-without-reasoning": ("provenance.reasoning", 1),
    "unknown-provenance-key": ("provenance.page", 1),
    "name-mismatch": ("name", 1),
    "unknown-true-class": ("rows.car", 1),
    "two-class-three-columns": ("rows.id", 3),
    "detection-above-one": ("detection.ood[1]", 1),
    "detection-negative": ("detection.ood", 1),
    "detection-bins-not-increasing": ("detection.range_bins_m", 1),
    "detection-bins-not-from-zero": ("detection.range_bins_m", 1),
    "detection-wrong-length": ("detection.bg", 1),
    "detection-list-without-bins": ("detection.id", 1),
    "detection-unknown-key": ("detection.range_bin_m", 1),
    "detection-missing-class": ("detection.bg", 1),
    "detection-interval-reversed": ("detection.interval95.id[0]", 1),
    "rows-by-range-sum": ("rows_by_range.ood[1]", 1),
    "rows-by-range-without-bins": ("rows_by_range.range_bins_m", 1),
    "rows-by-range-bin-count": ("rows_by_range.id", 1),
    "rows-by-range-negative": ("rows_by_range.bg[1][ood]", 1),
    "counts-by-range-zero-row": ("counts_by_range.bg[1]", 1),
    "rows-by-range-disagree-with-counts": ("rows_by_range.bg[1][id]", 2),
    "dirichlet-with-rows-by-range": ("sample", 1),
    "clearance-huge": ("clearance_m.ood", 1),
    "entry-huge": ("rows.id[id]", 2),
    "count-huge": ("counts.ood[id]", 2),
}


def test_corpus_and_table_agree():
    assert {p.stem for p in CORPUS.glob("*.toml")} == set(MALFORMED)


@pytest.mark.parametrize("stem", sorted(MALFORMED))
def test_malformed_file_is_rejected_with_one_line_per_problem(stem, capsys):
    path = CORPUS / f"{stem}.toml"
    field, n_messages = MALFORMED[stem]
    assert main(["perception", "validate", str(path)]) == 2
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == ""
    assert len(lines) == n_messages, err
    assert lines[0].startswith(f"{path}: {field}: "), lines[0]
    for line in lines:
        assert line.startswith(f"{path}: ")
        assert "expected" in line


@pytest.mark.parametrize("stem", ["clearance-huge", "entry-huge", "count-huge"])
def test_huge_numbers_are_rejected_without_overflow_warnings(stem, capsys):
    path = CORPUS / f"{stem}.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning would fail the test
        assert main(["perception", "validate", str(path)]) == 2
        assert main(["run", "--agent", str(path), "--objects", "3"]) == 2
    field, n_messages = MALFORMED[stem]
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 * n_messages  # validate, then run: one line per problem each
    assert all(f"{path}: {field.split('[')[0]}" in line for line in err)


@pytest.mark.parametrize("stem", ["row-sum-0.9", "not-toml", "unknown-label"])
def test_run_with_a_malformed_model_exits_2_and_writes_no_trace(stem, tmp_path, capsys):
    path = CORPUS / f"{stem}.toml"
    trace = tmp_path / "trace.json"
    assert main(["run", "--agent", str(path), "--objects", "3", "--trace", str(trace)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and MALFORMED[stem][0] in err
    assert not trace.exists()


def test_non_utf8_file_is_one_message(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"name = \xff\xfe\n")
    with pytest.raises(ModelFileError) as info:
        read_model_file(path)
    assert info.value.messages == (f"{path}: file: not UTF-8 text (byte 7), expected a TOML file",)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ModelFileError, match="nowhere.toml: file: cannot read"):
        read_model_file(tmp_path / "nowhere.toml")


def test_validate_reports_each_file_and_fails_if_any_fails(capsys):
    good = SHIPPED_DIR / "oracle.toml"
    bad = CORPUS / "negative-entry.toml"
    assert main(["perception", "validate", str(good), str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == f"{good}: ok (three-way, fixed)\n"
    assert err.startswith(f"{bad}: rows.ood[ood]")


def test_several_problems_are_all_reported(tmp_path):
    path = tmp_path / "many.toml"
    path.write_text(
        'name = "many"\ndescription = "x"\nlabels = ["id", "ood", "bg"]\nextra = 1\n'
        '[provenance]\nkind = "assumption"\nreasoning = "r"\n'
        "[rows]\nid = [0.5, 0.5, 0.5]\nood = [0, 1, 0]\nbg = [0, 0, -1]\n"
        "[clearance_m]\nid = 3\nood = -12\nbg = 0\n"
    )
    with pytest.raises(ModelFileError) as info:
        read_model_file(path)
    fields = [m.split(": ")[1] for m in info.value.messages]
    assert fields == ["extra", "rows.bg[bg]", "clearance_m.ood"]


def rounded_rows_file(tmp_path, ood_row):
    path = tmp_path / "rounded.toml"
    path.write_text(
        'name = "rounded"\ndescription = "x"\nlabels = ["id", "ood", "bg"]\n'
        '[provenance]\nkind = "assumption"\nreasoning = "r"\n'
        f"[rows]\nid = [1, 0, 0]\nood = {ood_row}\nbg = [0, 0, 1]\n"
        '[clearance_m]\nid = 3\nood = 12\nbg = "traversable"\n'
    )
    return path


def test_rounded_rows_are_renormalized_and_said_once(tmp_path):
    loaded = read_model_file(rounded_rows_file(tmp_path, "[0.104, 0.875, 0.020]"))
    np.testing.assert_allclose(loaded.model.row("ood"), np.array([0.104, 0.875, 0.020]) / 0.999)
    assert loaded.notes == ("rows renormalized to sum to 1 (ood summed to 0.999 as written)",)
    np.testing.assert_allclose(loaded.written_sums, [1.0, 0.999, 1.0])


@pytest.mark.parametrize(("row", "ok"), [("[0.1, 0.8, 0.105]", True), ("[0.1, 0.8, 0.106]", False)])
def test_renormalization_tolerance_is_0005(tmp_path, row, ok):
    path = rounded_rows_file(tmp_path, row)
    if ok:
        assert math.isclose(read_model_file(path).model.row("ood").sum(), 1.0)
    else:
        with pytest.raises(ModelFileError, match=r"rows\.ood: row sums to 1\.006"):
            read_model_file(path)


def test_an_interval_that_excludes_its_own_probability_is_said(tmp_path):
    path = rounded_rows_file(tmp_path, "[0.1, 0.8, 0.1]")
    intervals = (
        "[interval95]\nid = [[0.9, 1], [0, 0.1], [0, 0.1]]\n"
        "ood = [[0.05, 0.15], [0.85, 0.95], [0.05, 0.15]]\nbg = [[0, 0.1], [0, 0.1], [0.9, 1]]\n"
    )
    path.write_text(path.read_text() + intervals)
    (note,) = read_model_file(path).notes
    assert (
        note
        == "interval95 excludes the probability it is given for: ood->ood 0.8 outside [0.85, 0.95]"
    )
    path.write_text(path.read_text().replace("[0.85, 0.95]", "[0.75, 0.85]"))
    assert read_model_file(path).notes == ()


def test_exact_rows_have_no_note():
    assert read_model_file(SHIPPED_DIR / "oracle.toml").notes == ()


def test_counts_define_the_matrix(tmp_path):
    path = tmp_path / "counted.toml"
    path.write_text(
        'name = "counted"\ndescription = "x"\nlabels = ["object", "none"]\n'
        'sample = "dirichlet"\nprior = 0.5\n'
        '[provenance]\nkind = "assumption"\nreasoning = "r"\n'
        "[counts]\nid = [9, 1]\nood = [3, 1]\nbg = [1, 4]\n"
        '[clearance_m]\nobject = 12\nnone = "traversable"\n'
    )
    model = read_model_file(path).model
    np.testing.assert_allclose(model.matrix, [[0.9, 0.1], [0.75, 0.25], [0.2, 0.8]])
    np.testing.assert_array_equal(model.counts, [[9, 1], [3, 1], [1, 4]])
    assert (model.sample, model.prior) == ("dirichlet", 0.5)
    assert model.clearance_m == (12.0, None)


def test_label_order_sets_the_columns(tmp_path):
    path = tmp_path / "reordered.toml"
    path.write_text(
        'name = "reordered"\ndescription = "x"\nlabels = ["bg", "id", "ood"]\n'
        '[provenance]\nkind = "assumption"\nreasoning = "r"\n'
        "[rows]\nid = [0, 1, 0]\nood = [0, 0, 1]\nbg = [1, 0, 0]\n"
        '[clearance_m]\nid = 3\nood = 12\nbg = "traversable"\n'
    )
    model = read_model_file(path).model
    assert model.labels == ("bg", "id", "ood")
    np.testing.assert_array_equal(model.clearance_array, [np.nan, 3.0, 12.0])


row_stochastic = st.integers(2, 3).flatmap(
    lambda n: st.lists(
        st.lists(st.floats(0.0, 1e6, allow_nan=False), min_size=n, max_size=n).filter(
            lambda r: sum(r) > 1e-3
        ),
        min_size=3,
        max_size=3,
    )
)


@settings(max_examples=60, deadline=None)
@given(rows=row_stochastic, use_counts=st.booleans())
def test_written_model_reads_back_identically(tmp_path_factory, rows, use_counts):
    raw = np.array(rows)
    if use_counts:
        raw = np.floor(raw) + (np.floor(raw).sum(axis=1, keepdims=True) == 0)
    matrix = raw / raw.sum(axis=1, keepdims=True)
    make = three_way if raw.shape[1] == 3 else two_class
    model = make(
        "prop",
        matrix,
        description='quotes " and \\ and\ttabs',
        counts=raw if use_counts else None,
    )
    provenance = {"kind": "assumption", "reasoning": "line one\nline two \u00e9"}
    text = format_model_file(model, provenance=provenance, header=["a header"])
    tomllib.loads(text)
    folder = tmp_path_factory.mktemp("prop")
    loaded = write_model_file(folder / "prop.toml", text)
    back = read_model_file(folder / "prop.toml")
    for got in (loaded, back):
        assert got.model.labels == model.labels
        assert got.model.clearance_m == model.clearance_m
        assert got.model.description == model.description
        assert got.provenance == provenance
        if use_counts:
            np.testing.assert_array_equal(got.model.counts, model.counts)
            np.testing.assert_allclose(got.model.matrix, model.matrix, rtol=1e-12)
        else:
            np.testing.assert_allclose(got.model.matrix, model.matrix, rtol=1e-12, atol=1e-15)


def test_write_refuses_invalid_text_and_leaves_nothing(tmp_path):
    model = three_way("other-name", np.eye(3), description="d")
    text = format_model_file(model, provenance={"kind": "definition", "text": "t"})
    with pytest.raises(ModelFileError, match="name"):
        write_model_file(tmp_path / "target.toml", text)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_leaves_no_partial_file(tmp_path, monkeypatch):
    model = three_way("target", np.eye(3), description="d")
    text = format_model_file(model, provenance={"kind": "definition", "text": "t"})

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr("navsim.perception.files.os.replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_model_file(tmp_path / "target.toml", text)
    assert list(tmp_path.iterdir()) == []


def test_parse_model_text_uses_the_target_stem():
    text = (SHIPPED_DIR / "oracle.toml").read_text()
    assert parse_model_text(text, path=Path("x/oracle.toml")).model.name == "oracle"
    with pytest.raises(ModelFileError, match="name: 'oracle' differs"):
        parse_model_text(text, path=Path("x/copy.toml"))


def test_model_type_checks_sampling_fields():
    with pytest.raises(ValueError, match="needs counts"):
        PerceptionModel("m", ("id", "ood", "bg"), np.eye(3), (3.0, 12.0, None), sample="dirichlet")
    with pytest.raises(ValueError, match="sample must be one of"):
        PerceptionModel("m", ("id", "ood", "bg"), np.eye(3), (3.0, 12.0, None), sample="bayes")
    with pytest.raises(ValueError, match="prior must be > 0"):
        three_way("m", np.eye(3), counts=np.eye(3), sample="dirichlet", prior=0.0)


SENSING_TABLES = """
[detection]
range_bins_m = [0, 10, 20, 30]
id = [0.95, 0.90, 0.70]
ood = [0.60, 0.45, 0.30]
bg = [1.0, 1.0, 1.0]

[rows_by_range]
range_bins_m = [0, 15, 30]
id = [[0.9, 0.08, 0.02], [0.7, 0.2, 0.1]]
ood = [[0.1, 0.85, 0.05], [0.3, 0.6, 0.1]]
bg = [[0.0, 0.1, 0.9], [0.1, 0.4, 0.5]]
"""


def sensing_file(tmp_path, tables=SENSING_TABLES, name="sensing"):
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'name = "{name}"\ndescription = "x"\nlabels = ["id", "ood", "bg"]\n'
        '[provenance]\nkind = "assumption"\nreasoning = "r"\n'
        "[rows]\nid = [0.8, 0.15, 0.05]\nood = [0.2, 0.7, 0.1]\nbg = [0.05, 0.25, 0.7]\n"
        '[clearance_m]\nid = 3\nood = 12\nbg = "traversable"\n' + tables
    )
    return path


def test_sensing_tables_are_read_into_the_model(tmp_path):
    model = read_model_file(sensing_file(tmp_path)).model
    assert model.detection_bins_m == (0.0, 10.0, 20.0, 30.0)
    np.testing.assert_array_equal(model.detection[1], [0.60, 0.45, 0.30])
    assert model.range_bins_m == (0.0, 15.0, 30.0)
    np.testing.assert_allclose(model.range_matrices[1, 2], [0.1, 0.4, 0.5])
    np.testing.assert_allclose(model.matrix[0], [0.8, 0.15, 0.05])  # the summary stays


def test_a_constant_detection_table_has_one_bin(tmp_path):
    tables = "[detection]\nid = 0.9\nood = 0.5\nbg = 1\n"
    model = read_model_file(sensing_file(tmp_path, tables)).model
    assert model.detection_bins_m is None
    np.testing.assert_array_equal(model.detection, [[0.9], [0.5], [1.0]])


@pytest.mark.parametrize("with_counts", [False, True])
def test_sensing_tables_are_written_and_read_back(tmp_path, with_counts):
    base = three_way("round", np.eye(3), description="d")
    counts = np.array(
        [
            [[90, 8, 2], [10, 85, 5], [1, 10, 89]],
            [[70, 20, 10], [30, 60, 10], [10, 40, 50]],
        ]
    )
    model = dataclasses.replace(
        base,
        detection=np.array([[0.9, 0.8], [0.5, 0.4], [1.0, 1.0]]),
        detection_bins_m=(0.0, 15.0, 30.0),
        range_matrices=counts / counts.sum(axis=2, keepdims=True),
        range_bins_m=(0.0, 12.5, 30.0),
        range_counts=counts if with_counts else None,
    )
    detection_intervals = np.stack(
        [model.detection - 0.05, np.minimum(model.detection + 0.05, 1)], -1
    )
    range_intervals = np.stack(
        [model.range_matrices * 0.9, np.minimum(model.range_matrices * 1.1, 1)], -1
    )
    text = format_model_file(
        model,
        provenance={"kind": "definition", "text": "t"},
        detection_intervals=detection_intervals,
        range_intervals=range_intervals,
    )
    back = write_model_file(tmp_path / "round.toml", text)
    np.testing.assert_array_equal(back.model.detection, model.detection)
    assert back.model.detection_bins_m == model.detection_bins_m
    assert back.model.range_bins_m == model.range_bins_m
    np.testing.assert_allclose(back.model.range_matrices, model.range_matrices, rtol=1e-12)
    np.testing.assert_allclose(back.detection_intervals, detection_intervals, atol=1e-6)
    np.testing.assert_allclose(back.range_intervals, range_intervals, atol=1e-6)
    if with_counts:
        np.testing.assert_array_equal(back.model.range_counts, counts)
    else:
        assert back.model.range_counts is None


def test_show_prints_the_sensing_tables(tmp_path, capsys):
    assert main(["perception", "show", str(sensing_file(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "detection" in out and "0.450" in out and "[10, 20) m" in out
    assert "rows by range" in out and "[15, 30] m" in out
