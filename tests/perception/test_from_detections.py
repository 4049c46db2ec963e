import csv
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navsim.cli.main import main
from navsim.perception.detections import (
    DetectionTableError,
    NoveltyRecall,
    PredictedLabels,
    estimate,
    margins,
    novelty_offset,
    predict_three_way,
    read_detections,
)
from navsim.perception.files import read_model_file

CLASSES = ("id", "ood", "bg")
KNOWN = np.array([[0.80, 0.15, 0.05], [0.20, 0.70, 0.10], [0.05, 0.25, 0.70]])


def write_csv(path, header, rows):
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def predicted_table(path, matrix, n_per_class, seed=0, labels=CLASSES):
    rng = np.random.default_rng(seed)
    rows = []
    for c, true_class in enumerate(CLASSES):
        for k in range(n_per_class):
            rows.append([f"img{k}", true_class, labels[rng.choice(len(labels), p=matrix[c])]])
    return write_csv(path, ["image", "true", "predicted"], rows)


def build(tmp_path, table, *extra, out="model.toml"):
    return main(["perception", "from-detections", str(table), "--out", str(tmp_path / out), *extra])


def test_round_trip_recovers_a_known_matrix_within_sampling_error(tmp_path):
    n = 3000
    table = predicted_table(tmp_path / "det.csv", KNOWN, n, seed=1)
    assert build(tmp_path, table, "--bootstrap", "400") == 0
    loaded = read_model_file(tmp_path / "model.toml")
    sigma = np.sqrt(KNOWN * (1 - KNOWN) / n)
    assert np.all(np.abs(loaded.model.matrix - KNOWN) <= 4 * sigma)
    np.testing.assert_array_equal(loaded.model.counts.sum(axis=1), [n, n, n])
    low, high = loaded.intervals[..., 0], loaded.intervals[..., 1]
    assert np.sum((low <= KNOWN) & (KNOWN <= high)) >= 7
    np.testing.assert_allclose(high - low, 2 * 1.96 * sigma, rtol=0.3)
    assert loaded.provenance["kind"] == "detections"
    assert loaded.provenance["rows_used"] == 3 * n
    assert loaded.provenance["source"] == str(table)
    assert loaded.provenance["rule"] == "predicted labels from column 'predicted'"
    assert "seed 0" in loaded.provenance["bootstrap"]
    assert loaded.model.clearance_m == (3.0, 12.0, None)


def test_rows_echo_the_counts_and_the_file_is_deterministic(tmp_path):
    table = predicted_table(tmp_path / "det.csv", KNOWN, 200)
    assert build(tmp_path, table, "--out", str(tmp_path / "a.toml")) == 0
    assert build(tmp_path, table, "--out", str(tmp_path / "b.toml")) == 0
    assert build(tmp_path, table, "--out", str(tmp_path / "c.toml"), "--seed", "7") == 0
    a, b, c = ((tmp_path / f"{x}.toml").read_text() for x in "abc")
    assert a.replace('"a"', '"b"') == b
    assert a.split("[interval95]")[0].replace('"a"', '"c"') == c.split("[interval95]")[0]
    assert a.split("[interval95]")[1] != c.split("[interval95]")[1]
    raw = tomllib.loads(a)
    counts = np.array([raw["counts"][k] for k in CLASSES], dtype=float)
    rows = np.array([raw["rows"][k] for k in CLASSES])
    np.testing.assert_allclose(rows, counts / counts.sum(axis=1, keepdims=True), atol=5e-7)


def test_threshold_rule_builds_a_two_class_model(tmp_path):
    rng = np.random.default_rng(2)
    p_object = {"id": 0.9, "ood": 0.6, "bg": 0.2}
    threshold, n = 0.4, 4000
    rows = [["id", threshold], ["bg", threshold - 1e-9]]  # ties are objects
    for true_class, p in p_object.items():
        for _ in range(n):
            above = rng.random() < p
            rows.append([true_class, rng.uniform(threshold, 1) if above else rng.uniform(0, 0.39)])
    table = write_csv(tmp_path / "obj.csv", ["true", "objectness"], rows)
    assert build(tmp_path, table, "--threshold", str(threshold), "--bootstrap", "0") == 0
    model = read_model_file(tmp_path / "model.toml").model
    assert model.labels == ("object", "none")
    assert model.clearance_m == (12.0, None)
    expected = np.array([p_object[c] for c in CLASSES])
    assert np.all(
        np.abs(model.matrix[:, 0] - expected) <= 4 * np.sqrt(expected * (1 - expected) / n)
    )
    assert model.counts[0].sum() == n + 1 and model.counts[2].sum() == n + 1
    text = (tmp_path / "model.toml").read_text()
    assert "object where objectness >= 0.4, else none" in text and "[interval95]" not in text


def test_predicted_two_class_labels_make_a_two_class_model(tmp_path):
    matrix = np.array([[0.9, 0.1], [0.7, 0.3], [0.4, 0.6]])
    table = predicted_table(tmp_path / "det.csv", matrix, 100, labels=("object", "none"))
    assert build(tmp_path, table, "--bootstrap", "50") == 0
    assert read_model_file(tmp_path / "model.toml").model.labels == ("object", "none")


def scored_table(path, n_per_class, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for c, true_class in enumerate(CLASSES):
        scores = rng.normal(0, 1, (n_per_class, 3))
        scores[:, c] += 1.0
        scores[:, 1] -= 0.8  # the ood score is too timid without an offset
        rows += [[true_class, *s] for s in scores]
    return write_csv(path, ["true", "score_id", "score_ood", "score_bg"], rows)


def test_novelty_recall_rule_through_the_cli(tmp_path, capsys):
    table = scored_table(tmp_path / "scores.csv", 500)
    assert build(tmp_path, table, "--novelty-recall", "0.8", "--bootstrap", "200") == 0
    assert "tau = " in capsys.readouterr().out
    loaded = read_model_file(tmp_path / "model.toml")
    ood = loaded.model.counts[1]
    assert ood[1] / ood.sum() == pytest.approx(0.8)  # 400 of 500: reached exactly
    assert "smallest offset at which ood recall reaches 0.8" in loaded.provenance["rule"]
    assert "refitted" in loaded.provenance["bootstrap"]
    # the rule is refitted in every resample, so the ood recall never falls below R
    assert loaded.intervals[1, 1, 0] >= 0.8


def test_novelty_offset_by_hand():
    # ood margins max(id, bg) - ood: -0.2, 0.1, 0.3, 0.5, 0.5
    scores = np.array(
        [[0.0, 0.2, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.3], [0.5, 0.0, 0.0], [0.0, 0.0, 0.5]]
        + [[0.0, 9.0, 0.0]]  # an id detection: ignored when fitting
    )
    true = np.array([1, 1, 1, 1, 1, 0])
    np.testing.assert_allclose(margins(scores)[:5], [-0.2, 0.1, 0.3, 0.5, 0.5])
    assert novelty_offset(scores, true, 0.6) == 0.3
    assert novelty_offset(scores, true, 0.8) == 0.5  # ties at 0.5 both become ood: recall 1
    assert novelty_offset(scores, true, 0.2) == -0.2  # the offset may be negative
    assert predict_three_way(scores, 0.3).tolist() == [1, 1, 1, 0, 2, 1]
    with pytest.raises(ValueError, match="needs detections whose true class is ood"):
        novelty_offset(scores[5:], true[5:], 0.8)


def recall_at(scores, true, offset):
    ood = true == 1
    return float(np.mean(predict_three_way(scores[ood], offset) == 1))


score = st.integers(-3, 3).map(float) | st.floats(-5, 5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    rows=st.lists(st.tuples(st.integers(0, 2), score, score, score), min_size=1, max_size=40),
    recall=st.floats(0.01, 1.0),
)
def test_novelty_offset_is_the_smallest_reaching_the_recall(rows, recall):
    true = np.array([r[0] for r in rows] + [1])
    scores = np.array([r[1:] for r in rows] + [(0.0, 0.0, 1.0)])
    offset = novelty_offset(scores, true, recall)
    assert recall_at(scores, true, offset) >= recall - 1e-9
    assert recall_at(scores, true, np.nextafter(offset, -math.inf)) < recall - 1e-9
    candidates = margins(scores[true == 1])
    reaching = [t for t in candidates if recall_at(scores, true, t) >= recall - 1e-9]
    assert offset == min(reaching)


def test_bootstrap_is_seeded_by_its_argument():
    true = np.repeat([0, 1, 2], 50)
    features = np.random.default_rng(0).integers(0, 3, 150)
    first = estimate(true, features, rule=PredictedLabels(), labels=CLASSES, n_bootstrap=100, rng=3)
    again = estimate(true, features, rule=PredictedLabels(), labels=CLASSES, n_bootstrap=100, rng=3)
    other = estimate(true, features, rule=PredictedLabels(), labels=CLASSES, n_bootstrap=100, rng=4)
    np.testing.assert_array_equal(first.intervals, again.intervals)
    assert not np.array_equal(first.intervals, other.intervals)
    scores = np.random.default_rng(1).normal(size=(150, 3))
    refit = estimate(true, scores, NoveltyRecall(0.5), labels=CLASSES, n_bootstrap=50, rng=3)
    assert refit.intervals.shape == (3, 3, 2)


BAD_TABLE = [
    ["id", "id", "0.1"],
    ["cat", "ood", "0.2"],  # row 2: unknown true label
    ["ood", "", "0.3"],  # row 3: missing prediction
    ["bg", "blob", "0.4"],  # row 4: unknown predicted label
    ["bg"],  # row 5: short row
]


def test_bad_rows_are_named_and_nothing_is_written(tmp_path, capsys):
    table = write_csv(tmp_path / "bad.csv", ["true", "predicted", "extra"], BAD_TABLE)
    assert build(tmp_path, table) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        f"{table}: row 2 (line 3): true: unknown label 'cat', expected id, ood or bg",
        f"{table}: row 3 (line 4): predicted: missing value",
        f"{table}: row 4 (line 5): predicted: unknown label 'blob', expected id, ood, bg "
        "(three-way) or object, none (two-class), or missed (an object not detected)",
        f"{table}: row 5 (line 6): predicted: missing value",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]


def test_non_numeric_and_nan_scores_are_errors(tmp_path):
    table = write_csv(
        tmp_path / "s.csv",
        ["true", "score_id", "score_ood", "score_bg"],
        [["id", 1, 0, 0], ["ood", "nan", 0, 0], ["bg", 0, "high", 1]],
    )
    with pytest.raises(DetectionTableError) as info:
        read_detections(table, NoveltyRecall(0.8))
    assert info.value.messages == (
        f"{table}: row 2 (line 3): score_id: 'nan', expected a finite number",
        f"{table}: row 3 (line 4): score_ood: 'high', expected a finite number",
    )


def test_many_bad_rows_are_capped(tmp_path):
    table = write_csv(tmp_path / "t.csv", ["true", "predicted"], [["x", "id"]] * 50)
    with pytest.raises(DetectionTableError) as info:
        read_detections(table, PredictedLabels())
    assert len(info.value.messages) == 21
    assert info.value.messages[-1] == f"{table}: 30 more rows with errors"


def test_missing_column_class_and_mixed_labels(tmp_path):
    no_column = write_csv(tmp_path / "a.csv", ["truth", "predicted"], [["id", "id"]])
    with pytest.raises(DetectionTableError, match="column 'true': missing"):
        read_detections(no_column, PredictedLabels())
    no_bg = write_csv(tmp_path / "b.csv", ["true", "predicted"], [["id", "id"], ["ood", "bg"]])
    with pytest.raises(DetectionTableError, match="no detections of true class 'bg'"):
        read_detections(no_bg, PredictedLabels())
    mixed = write_csv(
        tmp_path / "c.csv", ["true", "predicted"], [["id", "id"], ["ood", "object"], ["bg", "bg"]]
    )
    with pytest.raises(DetectionTableError, match="mixes three-way labels"):
        read_detections(mixed, PredictedLabels())


def test_existing_out_is_kept_without_force(tmp_path, capsys):
    table = predicted_table(tmp_path / "det.csv", KNOWN, 20)
    (tmp_path / "model.toml").write_text("keep me")
    assert build(tmp_path, table) == 2
    assert (tmp_path / "model.toml").read_text() == "keep me"
    assert "exists" in capsys.readouterr().err
    assert build(tmp_path, table, "--force", "--bootstrap", "10") == 0
    assert read_model_file(tmp_path / "model.toml").model.name == "model"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--name", "other"], "--name: 'other' differs from the stem of --out"),
        (["--out", "x.txt"], "expected a path ending in .toml"),
        (["--novelty-recall", "1.5"], "expected a recall in (0, 1]"),
        (["--novelty-recall", "0.8", "--threshold", "0.5"], "not allowed with argument"),
        (["--prior", "2"], "--prior: only meaningful with --sample dirichlet"),
    ],
)
def test_bad_options_are_usage_errors(tmp_path, capsys, args, message):
    table = predicted_table(tmp_path / "det.csv", KNOWN, 20)
    assert build(tmp_path, table, *args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["det.csv"]


EDGES = (0.0, 10.0, 20.0, 30.0)
P_DETECT = np.array([[0.95, 0.85, 0.70], [0.60, 0.45, 0.30], [0.90, 0.80, 0.50]])
BY_RANGE = np.array(
    [
        [[0.9, 0.08, 0.02], [0.1, 0.85, 0.05], [0.05, 0.15, 0.8]],
        [[0.7, 0.2, 0.1], [0.3, 0.6, 0.1], [0.1, 0.4, 0.5]],
        [[0.4, 0.3, 0.3], [0.3, 0.3, 0.4], [0.2, 0.2, 0.6]],
    ]
)


def ranged_table(path, n, seed=0, with_missed=True):
    """n ground-truth objects per (true class, bin): detected with P_DETECT, labelled from
    BY_RANGE, otherwise (with_missed) a 'missed' row."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(3):
        for c, true_class in enumerate(CLASSES):
            for _ in range(n):
                distance = rng.uniform(EDGES[k], EDGES[k + 1])
                if rng.random() < P_DETECT[c, k]:
                    rows.append([true_class, CLASSES[rng.choice(3, p=BY_RANGE[k, c])], distance])
                elif with_missed:
                    rows.append([true_class, "missed", distance])
    return write_csv(path, ["true", "predicted", "range_m"], rows)


def test_range_bins_and_missed_rows_recover_the_binned_truth(tmp_path, capsys):
    n = 3000
    table = ranged_table(tmp_path / "det.csv", n, seed=2)
    args = ("--range-column", "range_m", "--range-bins", "0,10,20,30", "--bootstrap", "200")
    assert build(tmp_path, table, *args) == 0
    assert "missed objects" in capsys.readouterr().out
    loaded = read_model_file(tmp_path / "model.toml")
    model = loaded.model
    assert model.detection_bins_m == EDGES and model.range_bins_m == EDGES
    sigma = np.sqrt(P_DETECT * (1 - P_DETECT) / n)
    assert np.all(np.abs(model.detection - P_DETECT) <= 4 * sigma)
    low, high = loaded.detection_intervals[..., 0], loaded.detection_intervals[..., 1]
    assert np.sum((low <= P_DETECT) & (P_DETECT <= high)) >= 7
    np.testing.assert_allclose(high - low, 2 * 1.96 * sigma, rtol=0.3)
    detected = model.range_counts.sum(axis=2)  # (K, 3)
    sigma_rows = np.sqrt(BY_RANGE * (1 - BY_RANGE) / detected[:, :, None])
    assert np.all(np.abs(model.range_matrices - BY_RANGE) <= 4 * sigma_rows + 1e-12)
    inside = (loaded.range_intervals[..., 0] <= BY_RANGE) & (
        BY_RANGE <= loaded.range_intervals[..., 1]
    )
    assert inside.mean() >= 0.8
    np.testing.assert_array_equal(model.counts, model.range_counts.sum(axis=0))
    assert loaded.provenance["rows_used"] == 9 * n
    assert "range bins [0.0, 10.0, 20.0, 30.0] m" in loaded.provenance["rule"]
    assert "rows labelled 'missed'" in loaded.provenance["rule"]


def test_the_pooled_counts_and_intervals_are_those_of_the_table_without_range_and_misses(tmp_path):
    full = ranged_table(tmp_path / "full.csv", 300, seed=4)
    plain = ranged_table(tmp_path / "plain.csv", 300, seed=4, with_missed=False)
    binned = ("--range-column", "range_m", "--range-bins", "0,10,20,30", "--bootstrap", "100")
    assert build(tmp_path, full, *binned, out="full.toml") == 0
    assert build(tmp_path, plain, "--bootstrap", "100", out="plain.toml") == 0
    a = read_model_file(tmp_path / "full.toml")
    b = read_model_file(tmp_path / "plain.toml")
    np.testing.assert_array_equal(a.model.counts, b.model.counts)
    np.testing.assert_array_equal(a.intervals, b.intervals)
    assert b.model.detection is None and b.model.range_matrices is None


def test_missed_rows_without_a_range_column_give_one_probability_per_class(tmp_path):
    rows = [["id", "id"]] * 9 + [["id", "missed"]] + [["ood", "ood"]] * 3 + [["ood", "missed"]]
    rows += [["bg", "bg"]] * 5
    table = write_csv(tmp_path / "d.csv", ["true", "predicted"], rows)
    assert build(tmp_path, table, "--bootstrap", "50") == 0
    loaded = read_model_file(tmp_path / "model.toml")
    assert loaded.model.detection_bins_m is None
    np.testing.assert_array_equal(loaded.model.detection, [[0.9], [0.75], [1.0]])
    np.testing.assert_array_equal(loaded.model.counts.sum(axis=1), [9, 3, 5])
    assert loaded.detection_intervals.shape == (3, 1, 2)


def test_a_binned_model_flies(tmp_path):
    from navsim.agents import Agent
    from navsim.config import Scenario
    from navsim.episode import run_episode

    table = ranged_table(tmp_path / "det.csv", 200, seed=5)
    binned = ("--range-column", "range_m", "--range-bins", "0,10,20,30", "--bootstrap", "0")
    assert build(tmp_path, table, *binned) == 0
    model = read_model_file(tmp_path / "model.toml").model
    result = run_episode(Scenario(), Agent("binned", model), n_objects=30, seed=0)
    assert result.labels_drawn > 0


def test_novelty_recall_with_range_bins_refits_one_offset(tmp_path):
    rng = np.random.default_rng(3)
    table = scored_table(tmp_path / "scores.csv", 600)
    rows = list(csv.reader(table.read_text().splitlines()))
    rows[0].append("range_m")
    for row in rows[1:]:
        row.append(str(rng.uniform(0, 30)))
    write_csv(table, rows[0], rows[1:])
    args = ("--novelty-recall", "0.8", "--range-column", "range_m", "--range-bins", "0,15,30")
    assert build(tmp_path, table, *args, "--bootstrap", "50") == 0
    loaded = read_model_file(tmp_path / "model.toml")
    ood = loaded.model.range_counts[:, 1].sum(axis=0)
    assert ood[1] / ood.sum() == pytest.approx(0.8)  # one offset over every bin
    assert loaded.range_intervals.shape == (2, 3, 3, 2)


@pytest.mark.parametrize(
    ("rows", "extra", "message"),
    [
        ([["id", "id", 5]], ("--range-column", "range_m"), "--range-column: expected --range-bins"),
        ([["id", "id", 5]], ("--range-bins", "0,30"), "--range-bins: expected --range-column"),
        ([["id", "id", 5]], ("--range-column", "range_m", "--range-bins", "0,30,20"), "increasing"),
        ([["id", "id", 5]], ("--range-column", "range_m", "--range-bins", "5,30"), "expected 0"),
        (
            [["id", "id", 5]],
            ("--range-column", "range_m", "--range-bins", "0,x"),
            "edges in metres",
        ),
        (
            [["id", "id", 5]],
            ("--range-column", "range_m", "--range-bins", "0,30", "--sample", "dirichlet"),
            "--sample: range-binned rows are fixed",
        ),
        (
            [["id", "id", 35], ["ood", "ood", 5], ["bg", "bg", 5]],
            ("--range-column", "range_m", "--range-bins", "0,30"),
            "row 1 (line 2): range_m: '35', expected a distance in [0, 30] m",
        ),
        (
            [["id", "id", 5], ["ood", "ood", 5], ["bg", "bg", 5], ["id", "id", 25]],
            ("--range-column", "range_m", "--range-bins", "0,20,30"),
            "no detections of true class 'ood' in the bin [20, 30] m",
        ),
        (
            [["id", "id", 5], ["ood", "ood", 5], ["bg", "missed", 5]],
            (),
            "no detections of true class 'bg' (3 rows, 1 missed)",
        ),
    ],
)
def test_bad_range_and_missed_input_is_refused_by_name_and_writes_nothing(
    tmp_path, capsys, rows, extra, message
):
    table = write_csv(tmp_path / "t.csv", ["true", "predicted", "range_m"], rows)
    assert build(tmp_path, table, *extra) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert message in lines[0], lines
    assert captured.out == ""
    assert not (tmp_path / "model.toml").exists()
