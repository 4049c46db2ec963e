"""``navsim perception from-coco``: the command, its refusals, its determinism, and a flight."""

import json

import numpy as np
import pytest

from navsim.cli.main import main
from navsim.perception.files import read_model_file

UNKNOWN_OUT, BACKGROUND_OUT = 99, 98


def dataset(n_images=6):
    """Per image a car, a deer and a sign (ignored); the detector finds the car (as a car), the
    deer (as its 'unknown' output) on every other image, and one box of nothing (background)
    plus, on odd images, a car box of nothing; one more car box below the score floor."""
    gt = {
        "images": [{"id": i} for i in range(1, n_images + 1)],
        "categories": [
            {"id": 1, "name": "car"},
            {"id": 2, "name": "deer"},
            {"id": 3, "name": "sign"},
        ],  # fmt: skip
        "annotations": [],
    }
    dt = []
    for i in range(1, n_images + 1):
        for category, box in ((1, [0, 0, 20, 20]), (2, [100, 0, 30, 30]), (3, [0, 200, 8, 8])):
            gt["annotations"].append({
                "id": len(gt["annotations"]) + 1, "image_id": i, "category_id": category,
                "bbox": box, "area": box[2] * box[3], "iscrowd": 0,
                "range_distance_m": 5.0 + 3 * i,
            })  # fmt: skip
        dt.append({"image_id": i, "category_id": 1, "bbox": [1, 1, 20, 20], "score": 0.9})
        if i % 2 == 0:
            dt.append({"image_id": i, "category_id": UNKNOWN_OUT, "bbox": [100, 0, 30, 30],
                       "score": 0.7})  # fmt: skip
        dt.append({"image_id": i, "category_id": BACKGROUND_OUT, "bbox": [300, 300, 10, 10],
                   "score": 0.5, "range_distance_m": 4.0 * i})  # fmt: skip
        if i % 2 == 1:
            dt.append({"image_id": i, "category_id": 1, "bbox": [400, 0, 10, 10], "score": 0.6,
                       "range_distance_m": 3.0 * i})  # fmt: skip
        dt.append({"image_id": i, "category_id": 1, "bbox": [500, 0, 10, 10], "score": 0.1})
    return gt, dt


def write(tmp_path, gt=None, dt=None):
    base_gt, base_dt = dataset()
    gt_path, dt_path = tmp_path / "gt.json", tmp_path / "dt.json"
    for path, data in (
        (gt_path, base_gt if gt is None else gt),
        (dt_path, base_dt if dt is None else dt),
    ):
        path.write_text(data if isinstance(data, str) else json.dumps(data))
    return gt_path, dt_path


def argv(tmp_path, *extra, out="det.toml"):
    return [
        "perception", "from-coco", "--gt", str(tmp_path / "gt.json"), "--detections",
        str(tmp_path / "dt.json"), "--known", "car", "--unknown", "deer", "--ignore", "sign",
        "--unknown-category", str(UNKNOWN_OUT), "--background-category", str(BACKGROUND_OUT),
        "--out", str(tmp_path / out), *extra,
    ]  # fmt: skip


def test_from_coco_writes_the_expected_model_and_it_flies(tmp_path, capsys):
    write(tmp_path)
    assert main(argv(tmp_path, "--bootstrap", "200")) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {tmp_path / 'det.toml'}: 3-label model 'det' from 18 ")
    assert "6 detections below the score floor, 0 on ignore regions" in printed
    loaded = read_model_file(tmp_path / "det.toml")
    # id: 6 cars -> id; ood: 3 deer -> ood (3 missed); bg: 6 background + 3 car boxes
    np.testing.assert_array_equal(loaded.model.counts, [[6, 0, 0], [0, 3, 0], [3, 0, 6]])
    np.testing.assert_allclose(loaded.model.detection[:, 0], [1.0, 0.5, 1.0])
    assert loaded.provenance["note"].startswith("built by: navsim perception from-coco --gt ")
    for option in ("--iou 0.5", "--score-floor 0.2", "--bootstrap 200", "--seed 0", "--ignore"):
        assert option in loaded.provenance["note"]
    assert (
        main(["run", "--agent", str(tmp_path / "det.toml"), "--objects", "15", "--seed", "0"]) == 0
    )
    assert capsys.readouterr().out.startswith("det  N=15  seed=0: ")


def test_a_range_binned_model_flies_too(tmp_path, capsys):
    write(tmp_path)
    extra = ["--range-field", "range_distance_m", "--range-bins", "0,15,30", "--bootstrap", "50"]
    assert main(argv(tmp_path, *extra, out="ranged.toml")) == 0
    model = read_model_file(tmp_path / "ranged.toml").model
    assert model.range_bins_m == (0.0, 15.0, 30.0) and model.range_counts.sum() == 18
    capsys.readouterr()
    assert (
        main(["run", "--agent", str(tmp_path / "ranged.toml"), "--objects", "15", "--seed", "0"])
        == 0
    )


def test_the_same_seed_writes_the_same_bytes_and_another_seed_other_intervals(tmp_path):
    write(tmp_path)
    for out, seed in (("a.toml", "3"), ("b.toml", "3"), ("c.toml", "4")):
        assert main(argv(tmp_path, "--seed", seed, "--bootstrap", "300", out=out)) == 0
    a, b, c = ((tmp_path / f"{x}.toml").read_text() for x in "abc")
    assert a.replace('"a"', '"b"').replace("a.toml", "b.toml") == b
    assert (
        a.split("[counts]")[1].split("[interval95]")[0]
        == (c.split("[counts]")[1].split("[interval95]")[0])
    )
    assert a.split("[interval95]")[1] != c.split("[interval95]")[1]


def _mutated(change):
    def build():
        gt, dt = dataset()
        return change(gt, dt)

    return build


def _drop(record, key):
    del record[key]


def _add_bus(gt):
    gt["categories"].append({"id": 7, "name": "bus"})
    gt["annotations"].append({"id": 99, "image_id": 2, "category_id": 7, "bbox": [0, 90, 5, 5]})
    return gt


BAD = {
    "gt-not-json": (lambda: ('{"images": [', None), [], "gt.json: file: malformed JSON at line 1"),
    "dt-not-json": (lambda: (None, "[{]"), [], "dt.json: file: malformed JSON at line 1"),
    "gt-a-list": (lambda: ("[]", None), [], "gt.json: file: a JSON list, expected a COCO ground"),
    "dt-an-object": (
        lambda: (None, '{"annotations": []}'),
        [],
        "dt.json: file: a JSON object, expected a JSON list",
    ),
    "gt-without-annotations": (
        _mutated(lambda gt, dt: ({k: v for k, v in gt.items() if k != "annotations"}, dt)),
        [],
        "gt.json: annotations: missing, expected a list of object annotations",
    ),
    "annotation-without-bbox": (
        _mutated(lambda gt, dt: (_drop(gt["annotations"][4], "bbox") or gt, dt)),
        [],
        "gt.json: annotations[4].bbox: missing, expected [x, y, width, height] in pixels",
    ),
    "annotation-repeated-id": (
        _mutated(lambda gt, dt: (gt["annotations"][2].update(id=1) or gt, dt)),
        [],
        "gt.json: annotations[2].id: 1 repeats annotations[0].id, expected unique",
    ),
    "detection-without-score": (
        _mutated(lambda gt, dt: (gt, _drop(dt[3], "score") or dt)),
        [],
        "dt.json: [3].score: missing, expected a finite number",
    ),
    "detection-bad-bbox": (
        _mutated(lambda gt, dt: (gt, dt[0].update(bbox=[0, 0, -1, 5]) or dt)),
        [],
        "dt.json: [0].bbox: [0, 0, -1, 5], expected [x, y, width, height] in pixels",
    ),
    "unknown-category-name": (
        lambda: (None, None),
        ["--known", "caar"],
        "navsim perception from-coco: --known: 'caar' is not a category of",
    ),
    "category-in-two-lists": (
        lambda: (None, None),
        ["--unknown", "car"],
        "navsim perception from-coco: --unknown: 'car' is also in --known",
    ),
    "category-in-neither": (
        _mutated(lambda gt, dt: (_add_bus(gt), dt)),
        [],
        "gt.json: categories: 'bus' (1 objects) in neither --known nor --unknown, expected",
    ),
    "detection-on-a-foreign-image": (
        _mutated(lambda gt, dt: (gt, [*dt, {**dt[0], "image_id": 42}, {**dt[1], "image_id": 43}])),
        [],
        "dt.json: [24].image_id: 42 is not an image of {tmp}/gt.json, expected the id of one of "
        "its 6 images (1 more detections on images it lacks)",
    ),
    "no-detections": (lambda: (None, "[]"), [], "dt.json: file: no detection records"),
    "all-below-the-floor": (
        lambda: (None, None),
        ["--score-floor", "0.95"],
        "dt.json: score: no detection scores >= the score floor 0.95",
    ),
    "no-ood-detection": (
        _mutated(lambda gt, dt: (gt, [d for d in dt if d["category_id"] != UNKNOWN_OUT])),
        [],
        "dt.json: matching: no detection of true class 'ood'",
    ),
    "category-without-label": (
        lambda: (None, None),
        ["--background-category", "97"],
        "dt.json: [1].category_id: 98 predicts no label, expected a --known category, the "
        "--unknown-category or the --background-category (5 more detections)",
    ),
    "predicted-category-with-threshold": (
        lambda: (None, None),
        ["--threshold", "0.5"],
        "navsim perception from-coco: --unknown-category: only meaningful with rule (a)",
    ),
    "range-missing": (
        _mutated(lambda gt, dt: (_drop(gt["annotations"][3], "range_distance_m") or gt, dt)),
        ["--range-field", "range_distance_m", "--range-bins", "0,15,30"],
        "gt.json: annotations[3].range_distance_m: missing, expected a distance in [0, 30] m",
    ),
    "range-without-bins": (
        lambda: (None, None),
        ["--range-field", "range_distance_m"],
        "navsim perception from-coco: --range-field: expected --range-bins as well",
    ),
    "iou-zero": (lambda: (None, None), ["--iou", "0"], "argument --iou: expected an IoU in (0, 1]"),
    "gt-missing-file": (
        lambda: (None, None),
        ["--gt", "{tmp}/nowhere.json"],
        "nowhere.json: file: cannot read",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case, tmp_path, capsys):
    files, extra, needle = BAD[case]
    gt, dt = files()
    write(tmp_path, gt, dt)
    before = sorted(p.name for p in tmp_path.iterdir())
    extra = [word.replace("{tmp}", str(tmp_path)) for word in extra]
    code = main(argv(tmp_path, "--bootstrap", "20", *extra))
    out, err = capsys.readouterr()
    assert code == 2, err
    (line,) = err.splitlines()
    assert needle.replace("{tmp}", str(tmp_path)) in line
    assert out == "" and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_novelty_rule_needs_its_score_fields(tmp_path, capsys):
    write(tmp_path)
    labels = ("--unknown-category", "--background-category", str(UNKNOWN_OUT), str(BACKGROUND_OUT))
    args = [word for word in argv(tmp_path) if word not in labels]
    assert main([*args, "--novelty-recall", "0.9"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.endswith("dt.json: [0].score_id: missing, expected a finite number")


def test_an_existing_out_is_refused_without_force(tmp_path, capsys):
    write(tmp_path)
    assert main(argv(tmp_path, "--bootstrap", "0")) == 0
    first = (tmp_path / "det.toml").read_bytes()
    assert main(argv(tmp_path, "--bootstrap", "0", "--seed", "1")) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "--out:" in line and "exists, expected a new file (or --force)" in line
    assert (tmp_path / "det.toml").read_bytes() == first
    assert main(argv(tmp_path, "--bootstrap", "0", "--force")) == 0
