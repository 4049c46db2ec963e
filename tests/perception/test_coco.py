"""navsim.perception.coco: COCO files in, the rows of a detection table out.

The matching is held to pycocotools' own COCOeval (useCats = 0) detection by detection, and a
small hand-drawn set of boxes, whose every IoU is worked out below, to its exact counts.
"""

import contextlib
import copy
import csv
import io
import json

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from navsim.cli.main import main
from navsim.perception.coco import (
    BELOW_FLOOR,
    IGNORED,
    UNMATCHED,
    CocoError,
    estimate_coco,
    match,
    read_coco,
    read_detection_records,
    read_ground_truth,
)
from navsim.perception.detections import (
    DetectionTableError,
    NoveltyRecall,
    ObjectnessThreshold,
    PredictedLabels,
    estimate,
)
from navsim.perception.files import read_model_file

CAR, DEER, SIGN, PERSON = 1, 2, 3, 4
UNKNOWN_OUT, BACKGROUND_OUT = 99, 98
"""The detector's own outputs for 'unknown' and 'background': category ids the ground truth
does not have (COCOeval with its default catIds would drop such detections unseen)."""


def write_json(path, data):
    path.write_text(json.dumps(data))
    return path


def hand_gt(ranges=False):
    """Three images; every box a 10 x 10 square unless said otherwise (pixels).

    image 1: car A (id 10) at (0, 0), deer B (11) at (50, 50)
    image 2: deer C (12) 20 x 20 at (0, 0), a crowd region R (13, person) 50 x 50 at (100, 0),
             sign S (14) at (0, 100)
    image 3: cars D (15) at (0, 0), E (16) at (50, 0), G (19) at (100, 0); deer F (17) at
             (0, 50); sign T (18) at (101, 0), overlapping G
    """
    boxes = [
        (10, 1, CAR, [0, 0, 10, 10], 0),
        (11, 1, DEER, [50, 50, 10, 10], 0),
        (12, 2, DEER, [0, 0, 20, 20], 0),
        (13, 2, PERSON, [100, 0, 50, 50], 1),
        (14, 2, SIGN, [0, 100, 10, 10], 0),
        (15, 3, CAR, [0, 0, 10, 10], 0),
        (16, 3, CAR, [50, 0, 10, 10], 0),
        (17, 3, DEER, [0, 50, 10, 10], 0),
        (18, 3, SIGN, [101, 0, 10, 10], 0),
        (19, 3, CAR, [100, 0, 10, 10], 0),
    ]
    # distances in metres: bin [0, 10) holds A, B, E; bin [10, 30] holds C, D, F, G
    distance = {10: 5.0, 11: 5.0, 12: 20.0, 15: 20.0, 16: 3.0, 17: 12.0, 19: 25.0}
    annotations = []
    for ann, image, category, box, crowd in boxes:
        record = {
            "id": ann,
            "image_id": image,
            "category_id": category,
            "bbox": list(box),
            "area": box[2] * box[3],
            "iscrowd": crowd,
        }
        if ranges and ann in distance:
            record["range_distance_m"] = distance[ann]
        annotations.append(record)
    return {
        "images": [{"id": 1, "file_name": "a.jpg"}, {"id": 2}, {"id": 3}],
        "categories": [
            {"id": CAR, "name": "car"},
            {"id": DEER, "name": "deer"},
            {"id": SIGN, "name": "sign"},
            {"id": PERSON, "name": "person"},
        ],
        "annotations": annotations,
    }


# (image, category, box, score, what COCOeval makes of it, the annotation id it matches)
HAND_DETECTIONS = [
    (1, CAR, [0, 0, 10, 10], 0.9, "A: IoU 1", 10),
    (1, UNKNOWN_OUT, [50, 50, 10, 10], 0.8, "B: IoU 1", 11),
    (1, CAR, [1, 1, 10, 10], 0.7, "A is taken (IoU 81/119): bg", UNMATCHED),
    (1, CAR, [100, 100, 5, 5], 0.1, "below the floor 0.2", BELOW_FLOOR),
    (2, CAR, [0, 0, 20, 10], 0.95, "C: IoU 200/400 = 0.5 exactly, a match", 12),
    (2, BACKGROUND_OUT, [110, 10, 10, 10], 0.6, "inside the crowd region R", IGNORED),
    (2, CAR, [0, 100, 10, 10], 0.5, "S, an --ignore category: an ignore region", IGNORED),
    (2, BACKGROUND_OUT, [300, 300, 10, 10], 0.4, "nothing there: bg", UNMATCHED),
    (3, UNKNOWN_OUT, [0, 0, 10, 12], 0.3, "D: IoU 100/120", 15),
    (3, CAR, [200, 200, 10, 10], 0.9, "nothing there: bg", UNMATCHED),
    (3, CAR, [101, 0, 10, 10], 0.6, "G (IoU 90/110) before T (IoU 1): regular first", 19),
]
# detection ranges (only a bg row's own is read; the first one's is a decoy)
HAND_RANGES = {0: 28.0, 2: 5.0, 7: 25.0, 9: 8.0}


def hand_dt(ranges=False, scores=False):
    records = []
    for j, (image, category, box, score, _, _) in enumerate(HAND_DETECTIONS):
        record = {"image_id": image, "category_id": category, "bbox": list(box), "score": score}
        if ranges and j in HAND_RANGES:
            record["range_distance_m"] = HAND_RANGES[j]
        if scores:
            record |= {"score_id": 0.1 * j % 0.7, "score_ood": 0.05 * j, "score_bg": 0.3}
        records.append(record)
    return records


@pytest.fixture
def hand(tmp_path):
    return write_json(tmp_path / "gt.json", hand_gt()), write_json(tmp_path / "dt.json", hand_dt())


HAND_OPTIONS = dict(known=["car"], unknown=["deer"], ignore=["sign"])
HAND_LABELS = dict(unknown_category=str(UNKNOWN_OUT), background_category=str(BACKGROUND_OUT))


def test_hand_drawn_boxes_match_as_worked_out(hand):
    gt_path, dt_path = hand
    coco = read_coco(gt_path, dt_path, PredictedLabels("category_id"), **HAND_OPTIONS,
                     **HAND_LABELS)  # fmt: skip
    ids = [a["id"] for a in hand_gt()["annotations"]]
    found = [ids[k] if k >= 0 else k for k in coco.matching.detection_object]
    assert found == [d[5] for d in HAND_DETECTIONS]
    missed = [ids[k] for k in np.flatnonzero(coco.matching.object_detection == UNMATCHED)]
    assert missed == [16, 17]  # E and F; R, S, T are ignore regions, never missed
    ignored = [ids[k] for k in np.flatnonzero(coco.matching.object_detection == IGNORED)]
    assert ignored == [13, 14, 18]
    assert (coco.below_floor, coco.ignored_detections) == (1, 2)
    assert coco.matching.max_dets == 4  # image 3 keeps four detections


def test_hand_drawn_boxes_give_the_hand_computed_model(hand, tmp_path):
    # rows: id = A (car -> id), D (unknown -> ood), G (car -> id); ood = B (ood), C (car: id);
    # bg = the three detections of nothing: car, background, car; missed: E (id), F (ood)
    gt_path, dt_path = hand
    out = tmp_path / "hand.toml"
    argv = ["perception", "from-coco", "--gt", str(gt_path), "--detections", str(dt_path),
            "--known", "car", "--unknown", "deer", "--ignore", "sign", "--unknown-category",
            str(UNKNOWN_OUT), "--background-category", str(BACKGROUND_OUT), "--out", str(out),
            "--bootstrap", "100"]  # fmt: skip
    assert main(argv) == 0
    loaded = read_model_file(out)
    model = loaded.model
    np.testing.assert_array_equal(model.counts, [[2, 1, 0], [1, 1, 0], [2, 0, 1]])
    np.testing.assert_allclose(model.detection[:, 0], [3 / 4, 2 / 3, 1.0])
    assert loaded.provenance["rows_used"] == 10
    assert "useCats = 0, bbox IoU >= 0.5" in loaded.provenance["rule"]
    assert "(1 of 11)" in loaded.provenance["rule"]
    assert "resamples of the 3 images" in loaded.provenance["bootstrap"]
    assert model.clearance_m == (3.0, 12.0, None)


def test_without_ignore_the_sign_objects_are_refused_and_with_known_they_are_objects(hand):
    gt_path, dt_path = hand
    with pytest.raises(CocoError, match=r"categories: 'sign' \(2 objects\) in neither"):
        read_coco(gt_path, dt_path, PredictedLabels("category_id"), known=["car"],
                  unknown=["deer"], **HAND_LABELS)  # fmt: skip
    coco = read_coco(gt_path, dt_path, PredictedLabels("category_id"), known=["car", "sign"],
                     unknown=["deer"], **HAND_LABELS)  # fmt: skip
    # S is an object now: the car detection on it is a true id; the last detection takes T
    # (IoU 1 beats G's 90/110 once both are regular), and G is missed
    assert coco.matching.detection_object[6] == 4 and coco.matching.detection_object[10] == 8
    assert coco.matching.object_detection[9] == UNMATCHED


def test_range_of_a_matched_or_missed_object_is_its_annotations_and_of_bg_the_detections(
    tmp_path,
):
    gt_path = write_json(tmp_path / "gt.json", hand_gt(ranges=True))
    dt_path = write_json(tmp_path / "dt.json", hand_dt(ranges=True))
    coco = read_coco(gt_path, dt_path, PredictedLabels("category_id"), **HAND_OPTIONS,
                     **HAND_LABELS, range_field="range_distance_m",
                     range_bins_m=(0, 10, 30))  # fmt: skip
    result = estimate_coco(coco, PredictedLabels("category_id"), n_bootstrap=0)
    # [0, 10): A (id -> id), B (ood -> ood), bg 5 m and 8 m (both car -> id); E missed
    # [10, 30]: D (id -> ood), G (id -> id), C (ood -> id), bg 25 m (background); F missed
    np.testing.assert_array_equal(
        result.range_counts,
        [[[1, 0, 0], [0, 1, 0], [2, 0, 0]], [[1, 1, 0], [1, 0, 0], [0, 0, 1]]],
    )
    np.testing.assert_allclose(result.detection, [[1 / 2, 1.0], [1.0, 1 / 2], [1.0, 1.0]])
    np.testing.assert_array_equal(result.counts, [[2, 1, 0], [1, 1, 0], [2, 0, 1]])


def test_the_threshold_rule_reads_the_score_and_makes_a_two_class_model(hand):
    gt_path, dt_path = hand
    rule = ObjectnessThreshold(0.5, "score")
    coco = read_coco(gt_path, dt_path, rule, **HAND_OPTIONS)
    result = estimate_coco(coco, rule, n_bootstrap=0)
    # id: A 0.9, D 0.3, G 0.6; ood: B 0.8, C 0.95; bg: 0.7, 0.4, 0.9
    assert result.labels == ("object", "none")
    np.testing.assert_array_equal(result.counts, [[2, 1], [2, 0], [2, 1]])
    assert "object where score >= 0.5, else none" in result.rule


def test_the_novelty_rule_counts_what_from_detections_counts_on_the_same_rows(hand, tmp_path):
    gt_path = write_json(tmp_path / "gt.json", hand_gt())
    dt_path = write_json(tmp_path / "dts.json", hand_dt(scores=True))
    rule = NoveltyRecall(0.5)
    coco = read_coco(gt_path, dt_path, rule, **HAND_OPTIONS)
    result = estimate_coco(coco, rule, n_bootstrap=0)
    table = coco.table
    classes = ("id", "ood", "bg")
    with open(tmp_path / "rows.csv", "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["true", "score_id", "score_ood", "score_bg"])
        for true, row in zip(table.true[~table.missed], table.features[~table.missed]):
            writer.writerow([classes[true], *(repr(float(x)) for x in row)])
    argv = ["perception", "from-detections", str(tmp_path / "rows.csv"), "--out",
            str(tmp_path / "rows.toml"), "--novelty-recall", "0.5", "--bootstrap", "0"]  # fmt: skip
    assert main(argv) == 0
    np.testing.assert_array_equal(read_model_file(tmp_path / "rows.toml").model.counts,
                                  result.counts)  # fmt: skip
    assert result.offset is not None and result.counts[1].sum() == 2


def random_coco(seed, n_images=8, crowded_image=True):
    """Objects of four categories (some crowd regions) and detections near and far from them:
    jittered copies, duplicates with tied scores, and on one image more than COCOeval's default
    100 detections."""
    rng = np.random.default_rng(seed)
    images = [{"id": 100 + i} for i in range(n_images)]
    annotations, detections = [], []
    for image in images:
        for _ in range(rng.integers(3, 9)):
            x, y = rng.uniform(0, 400, 2)
            w, h = rng.uniform(5, 60, 2)
            crowd = int(rng.random() < 0.1)
            annotations.append({
                "id": len(annotations) + 1, "image_id": image["id"],
                "category_id": int(rng.integers(1, 5)), "bbox": [x, y, w, h],
                "area": w * h, "iscrowd": crowd,
            })  # fmt: skip
            for _ in range(rng.integers(0, 4)):
                jitter = rng.normal(0, 0.15, 4) * [w, h, w, h]
                detections.append({
                    "image_id": image["id"], "category_id": int(rng.integers(1, 5)),
                    "bbox": [x + jitter[0], y + jitter[1], abs(w + jitter[2]),
                             abs(h + jitter[3])],
                    "score": float(np.round(rng.random(), 1)),  # ties are common
                })  # fmt: skip
        for _ in range(rng.integers(0, 5)):
            detections.append({
                "image_id": image["id"], "category_id": int(rng.integers(1, 5)),
                "bbox": [*rng.uniform(0, 400, 2), *rng.uniform(5, 60, 2)],
                "score": float(rng.random()),
            })  # fmt: skip
    if crowded_image:
        base = annotations[0]
        for k in range(250):
            x, y, w, h = base["bbox"]
            detections.append({
                "image_id": base["image_id"], "category_id": 1 + k % 4,
                "bbox": [x + k % 7, y + k % 5, w, h], "score": float(rng.random()),
            })  # fmt: skip
    categories = [{"id": c, "name": n} for c, n in ((1, "car"), (2, "truck"), (3, "deer"),
                                                    (4, "moose"))]  # fmt: skip
    return {"images": images, "annotations": annotations, "categories": categories}, detections


def reference_matching(gt_path, detections, floor, iou, max_dets=10_000, objects=False):
    """pycocotools, as a user would call it: per detection of the file, the annotation id it
    matched, 0 for none, or 'ignored' / 'floor' (with ``objects``, also per annotation id the
    file position of the detection that matched it, 'missed' or 'ignored')."""
    kept = [j for j, d in enumerate(detections) if d["score"] >= floor]
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO(str(gt_path))
        coco_dt = coco_gt.loadRes([copy.deepcopy(detections[j]) for j in kept])
        evaluator = COCOeval(coco_gt, coco_dt, "bbox")
        evaluator.params.useCats = 0
        evaluator.params.iouThrs = np.array([iou])
        evaluator.params.areaRng, evaluator.params.areaRngLbl = [[0, 1e10]], ["all"]
        evaluator.params.maxDets = [max_dets]
        evaluator.evaluate()
    status, found = ["floor"] * len(detections), {}
    for record in evaluator.evalImgs:
        if record is None:
            continue
        for dt_id, gt_id, ignored in zip(
            record["dtIds"], record["dtMatches"][0], record["dtIgnore"][0], strict=True
        ):
            status[kept[dt_id - 1]] = "ignored" if ignored else int(gt_id)
        for gt_id, dt_id, ignored in zip(
            record["gtIds"], record["gtMatches"][0], record["gtIgnore"], strict=True
        ):
            found[gt_id] = "ignored" if ignored else kept[int(dt_id) - 1] if dt_id else "missed"
    return (status, found) if objects else status


def ours(coco_matching, gt, objects=False):
    ids = [a["id"] for a in gt["annotations"]]
    named = {UNMATCHED: 0, IGNORED: "ignored", BELOW_FLOOR: "floor"}
    status = [ids[k] if k >= 0 else named[int(k)] for k in coco_matching.detection_object]
    named = {UNMATCHED: "missed", IGNORED: "ignored"}
    found = {
        ids[k]: int(j) if j >= 0 else named[int(j)]
        for k, j in enumerate(coco_matching.object_detection)
    }
    return (status, found) if objects else status


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("floor", "iou"), [(0.2, 0.5), (0.0, 0.75), (0.5, 0.3)])
def test_matching_equals_pycocotools_cocoeval_detection_by_detection(seed, floor, iou, tmp_path):
    gt, detections = random_coco(seed)
    gt_path = write_json(tmp_path / "gt.json", gt)
    dt_path = write_json(tmp_path / "dt.json", detections)
    ground_truth = read_ground_truth(gt_path)
    matching = match(ground_truth, read_detection_records(dt_path, ground_truth),
                     iou=iou, score_floor=floor)  # fmt: skip
    expected, objects = reference_matching(gt_path, detections, floor, iou, objects=True)
    assert ours(matching, gt, objects=True) == (expected, objects)
    # the data exercise what the matching must get right: ignore regions, unmatched, cut-off
    assert "ignored" in expected and 0 in expected and "missed" in objects.values()
    assert reference_matching(gt_path, detections, floor, iou, max_dets=100) != expected
    matched = [s for s in expected if isinstance(s, int) and s > 0]
    assert len(matched) == len(set(matched))  # one detection per (non-crowd) object


def test_detections_of_categories_the_ground_truth_lacks_are_matched_too(tmp_path):
    gt, detections = random_coco(0, crowded_image=False)
    gt_path = write_json(tmp_path / "gt.json", gt)
    expected = reference_matching(gt_path, detections, 0.2, 0.5)
    for d in detections:  # the detector's own ids, e.g. an 'unknown' output
        d["category_id"] += 90
    dt_path = write_json(tmp_path / "dt.json", detections)
    ground_truth = read_ground_truth(gt_path)
    matching = match(ground_truth, read_detection_records(dt_path, ground_truth))
    assert ours(matching, gt) == expected


def test_the_bootstrap_resamples_images(tmp_path):
    # every row on one image: each resample is that image again, so every interval is the
    # point estimate; a row bootstrap (from-detections) would spread them. Images 2 and 3 move
    # 1000 pixels apart per image into image 1, so every match stays as in the hand drawing.
    gt, dt = hand_gt(), hand_dt()
    for record in gt["annotations"] + dt:
        record["bbox"][0] += 1000 * (record["image_id"] - 1)
        record["image_id"] = 1
    gt_path = write_json(tmp_path / "gt.json", gt)
    dt_path = write_json(tmp_path / "dt.json", dt)
    rule = PredictedLabels("category_id")
    coco = read_coco(gt_path, dt_path, rule, **HAND_OPTIONS, **HAND_LABELS)
    result = estimate_coco(coco, rule, n_bootstrap=200, rng=3)
    matrix = result.counts / result.counts.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(result.intervals[..., 0], matrix)
    np.testing.assert_allclose(result.intervals[..., 1], matrix)
    np.testing.assert_allclose(result.detection_intervals[..., 0], result.detection)
    assert "resamples of the 1 images" in result.bootstrap


def test_image_bootstrap_is_deterministic_and_seeded(tmp_path):
    gt, detections = random_coco(4, n_images=12, crowded_image=False)
    gt_path = write_json(tmp_path / "gt.json", gt)
    dt_path = write_json(tmp_path / "dt.json", detections)
    rule = PredictedLabels("category_id")
    options = dict(known=["car", "truck"], unknown=["deer", "moose"],
                   unknown_category="deer", background_category="moose")  # fmt: skip
    coco = read_coco(gt_path, dt_path, rule, **options)
    a, b, c = (estimate_coco(coco, rule, n_bootstrap=300, rng=s) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.intervals, b.intervals)
    np.testing.assert_array_equal(a.detection_intervals, b.detection_intervals)
    assert not np.array_equal(a.intervals, c.intervals)
    low, high = a.intervals[..., 0], a.intervals[..., 1]
    matrix = a.counts / a.counts.sum(axis=1, keepdims=True)
    assert np.all(low <= matrix + 1e-12) and np.all(matrix <= high + 1e-12)


def test_the_image_bootstrap_refits_the_novelty_offset(tmp_path):
    gt_path = write_json(tmp_path / "gt.json", hand_gt())
    dt_path = write_json(tmp_path / "dts.json", hand_dt(scores=True))
    rule = NoveltyRecall(0.5)
    coco = read_coco(gt_path, dt_path, rule, **HAND_OPTIONS)
    result = estimate_coco(coco, rule, n_bootstrap=50, rng=1)
    assert result.bootstrap.endswith(
        "; the offset refitted in each; detection intervals from the same resamples"
    )
    assert np.all(result.intervals[..., 0] <= result.intervals[..., 1])


def test_too_few_images_for_a_bootstrap_is_refused_in_one_line():
    # 12 strata (3 classes x 4 bins), each on an image of its own among 1,000: a resample holds
    # all of them with probability about 0.63^12 = 0.4%, below the 1% the redraws allow
    rule = PredictedLabels("predicted")
    true = np.array([c for _ in range(4) for c in range(3)])
    groups = np.arange(12)
    ranges = np.repeat([1.0, 11.0, 21.0, 31.0], 3)
    padding = 988  # images holding a missed id object each
    true = np.concatenate([true, np.zeros(padding, dtype=int)])
    features = np.concatenate([true[:12], -np.ones(padding, dtype=int)])
    missed = np.arange(true.size) >= 12
    groups = np.concatenate([groups, 12 + np.arange(padding)])
    ranges = np.concatenate([ranges, np.full(padding, 5.0)])
    with pytest.raises(DetectionTableError, match=r"^bootstrap: \d+ resamples of the 1000 images"):
        estimate(true, features, rule, labels=("id", "ood", "bg"), n_bootstrap=10, rng=0,
                 missed=missed, ranges_m=ranges, range_bins_m=(0, 10, 20, 30, 40), groups=groups,
                 group_noun="image")  # fmt: skip
