"""Perception models from a detector's COCO files: ground truth and detections in, rows out.

``navsim perception from-coco`` starts where a detector's evaluation starts: a COCO ground-truth
file (images, annotations, categories) and a COCO results file (one record per detection:
``image_id``, ``category_id``, ``bbox`` [x, y, width, height] in pixels, ``score``). It turns
them into the rows ``navsim.perception.detections`` estimates a model from, so that the
estimate, its rules, range bins, bootstrap and provenance are from-detections' own:

1. **Score floor.** Detections with ``score`` < the floor (the paper's 0.2) are dropped first.
2. **Matching** by pycocotools' ``COCOeval`` itself (``evaluateImg``), class-agnostic
   (``params.useCats = 0``: a detection may match an object of any category, the open-set
   classes are decided afterwards), at one IoU threshold (``iouThrs = [iou]``, a match needs
   IoU >= it), area range 'all' and ``maxDets`` = the most detections on one image, so that no
   detection is cut (COCOeval's default keeps the 100 best per image). Greedy by score: each
   detection, best first, takes the unmatched object of highest IoU, regular objects before
   ignore regions. Ignore regions are COCO's crowd annotations (``iscrowd = 1``: IoU is then
   the intersection over the detection's area, and a region absorbs any number of detections)
   plus every object of an ``--ignore`` category (an ordinary box that is matched at most once).
   As in pycocotools, an annotation's own ``ignore`` key has no effect (COCOeval overwrites it
   with ``iscrowd``).
3. **Classes.** A detection matched to an object is a row of that object's class: ``id`` for
   a ``--known`` category, ``ood`` for an ``--unknown`` one; a detection matching nothing is a
   ``bg`` row; one matched to an ignore region is no row at all. An object no detection matched
   is a missed row of its class (the detection probability, detected / (detected + missed));
   ignore regions are never missed. A ``bg`` row is always detected, so P(detected | bg) = 1.
4. **Predicted labels**, by one of from-detections' rules: (a) the detection's category (a known
   category predicts ``id``, the detector's own unknown category ``ood``, its background
   category ``bg``), (b) three score fields per detection with a novelty recall, (c) an
   objectness field (default ``score``) with a threshold, for a two-class model.
5. **Range** (optional): a field in metres, read from the matched or missed object's annotation
   and, for a ``bg`` row (no object), from the detection record.

Rows are independent neither within an image nor across a detector's boxes on one object, so
the bootstrap draws whole images (``estimate(groups=...)``). Files are validated at the
boundary: every problem is one line naming the file, the record and the field, and what was
expected. Image, annotation and category ids are COCO's integers; COCOeval is given its own
annotation ids 1..G (a match is stored as an id, 0 meaning none, so a file's id 0 would read as
unmatched), which leaves the matching itself unchanged.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from navsim.config import TRUE_CLASSES
from navsim.perception.detections import (
    DEFAULT_BOOTSTRAP,
    DetectionTable,
    DetectionTableError,
    Estimate,
    NoveltyRecall,
    ObjectnessThreshold,
    PredictedLabels,
    Rule,
    estimate,
    range_bins,
)
from navsim.perception.model import THREE_WAY_LABELS, TWO_CLASS_LABELS

DEFAULT_IOU = 0.5
"""IoU a detection needs with an object to match it (COCO's AP50 threshold)."""

DEFAULT_SCORE_FLOOR = 0.2
"""The paper's score floor: detections scoring below it are dropped before matching."""

AREA_ALL: tuple[float, float] = (0.0**2, 1e5**2)
"""COCOeval's area range 'all' in square pixels."""

UNMATCHED = -1
"""A detection that matched no object (a bg row), or an object no detection matched (missed)."""

IGNORED = -2
"""A detection matched to an ignore region, or an object that is one: counted nowhere."""

BELOW_FLOOR = -3
"""A detection dropped by the score floor before matching."""

PREDICTED_FIELD = "category_id"
"""Rule (a) reads each detection's category."""

_ID, _OOD, _BG = (TRUE_CLASSES.index(c) for c in ("id", "ood", "bg"))
_SHOWN = 12
"""Category names listed in a message before the rest are counted."""


class CocoError(DetectionTableError):
    """A COCO file or option that cannot be used: one line, naming the file or the option.

    ``option`` is the command-line option at fault ("--known"), or None for a file's problem
    (the message then starts with the file).
    """

    def __init__(self, message: str, *, option: str | None = None) -> None:
        super().__init__([message])
        self.option = option


@dataclass(frozen=True)
class GroundTruth:
    """A COCO ground-truth file, validated.

    Attributes:
        path: the file as given.
        sha256: the hex SHA-256 of its bytes.
        image_ids: every image id, in file order.
        categories: category id -> name.
        annotations: the annotation records as read (for extra fields such as a range).
        image_id: (G,) image of each annotation.
        category_id: (G,) category of each annotation.
        bbox: (G, 4) [x, y, width, height] in pixels, width and height >= 0.
        area: (G,) the annotation's ``area`` in square pixels (width * height where absent).
        iscrowd: (G,) True for crowd regions (absent: False).
    """

    path: str
    sha256: str
    image_ids: tuple[int, ...]
    categories: dict[int, str]
    annotations: tuple[dict, ...]
    image_id: np.ndarray
    category_id: np.ndarray
    bbox: np.ndarray
    area: np.ndarray
    iscrowd: np.ndarray


@dataclass(frozen=True)
class Detections:
    """A COCO results file (a list of detection records), validated against its ground truth.

    Attributes:
        path: the file as given.
        sha256: the hex SHA-256 of its bytes.
        records: the records as read, in file order.
        image_id: (D,) image of each detection, an image of the ground truth.
        category_id: (D,) the detector's category of each detection (any integer).
        bbox: (D, 4) [x, y, width, height] in pixels, width and height >= 0.
        score: (D,) the detection's score, finite.
    """

    path: str
    sha256: str
    records: tuple[dict, ...]
    image_id: np.ndarray
    category_id: np.ndarray
    bbox: np.ndarray
    score: np.ndarray


@dataclass(frozen=True)
class Matching:
    """COCOeval's class-agnostic matching of a detections file to its ground truth.

    Attributes:
        detection_object: (D,) per detection, in file order: the index (in the ground truth's
            annotation list) of the object it matched, or UNMATCHED, IGNORED or BELOW_FLOOR.
        object_detection: (G,) per annotation: the index of the detection that matched it,
            UNMATCHED (missed) or IGNORED (an ignore region, COCOeval's ``gtIgnore``: a crowd
            region, an object of an ignored category, or one outside the area range).
        max_dets: the per-image detection cap COCOeval was given: the most detections kept
            on one image, so none is cut.
        iou: the IoU threshold.
        score_floor: the score floor applied first.
    """

    detection_object: np.ndarray
    object_detection: np.ndarray
    max_dets: int
    iou: float
    score_floor: float


@dataclass(frozen=True)
class CocoTable:
    """The rows of a detection table built from COCO files, and how they were obtained.

    Rows are the detections kept (score >= floor, not on an ignore region), in file order,
    then the missed objects, in annotation order.

    Attributes:
        table: true classes, the rule's features, labels, missed flags and ranges, as
            ``navsim.perception.detections.estimate`` reads them.
        images: (n,) the image id of each row: the bootstrap resamples images.
        ground_truth: the ground-truth file.
        detections: the detections file.
        matching: the matching.
        known: the --known category names; unknown, ignore likewise.
        predicted: rule (a): the text saying which category predicts which label; else "".
    """

    table: DetectionTable
    images: np.ndarray
    ground_truth: GroundTruth
    detections: Detections
    matching: Matching
    known: tuple[str, ...]
    unknown: tuple[str, ...]
    ignore: tuple[str, ...]
    predicted: str = ""

    @property
    def below_floor(self) -> int:
        """Detections dropped by the score floor."""
        return int(np.sum(self.matching.detection_object == BELOW_FLOOR))

    @property
    def ignored_detections(self) -> int:
        """Detections matched to an ignore region."""
        return int(np.sum(self.matching.detection_object == IGNORED))


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _kind(value: object) -> str:
    names = {dict: "a JSON object", list: "a JSON list", str: "a string", bool: "a boolean"}
    return names.get(type(value), "a number" if _is_number(value) else _shown(value))


def _load_json(path: str | Path, expected: str) -> tuple[object, str]:
    """The parsed JSON of ``path`` and the SHA-256 of its bytes; one-line errors."""
    label = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise CocoError(f"{label}: file: cannot read ({exc.strerror or exc})") from None
    try:
        data = json.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise CocoError(f"{label}: file: not UTF-8 text, expected {expected}") from None
    except json.JSONDecodeError as exc:
        raise CocoError(
            f"{label}: file: malformed JSON at line {exc.lineno} column {exc.colno} "
            f"({exc.msg}), expected {expected}"
        ) from None
    return data, hashlib.sha256(raw).hexdigest()


def _bbox(label: str, where: str, record: dict) -> list[float]:
    if "bbox" not in record:
        raise CocoError(f"{label}: {where}.bbox: missing, expected [x, y, width, height] in pixels")
    box = record["bbox"]
    if not (
        isinstance(box, list)
        and len(box) == 4
        and all(_is_number(v) for v in box)
        and box[2] >= 0
        and box[3] >= 0
    ):
        raise CocoError(
            f"{label}: {where}.bbox: {_shown(box)}, expected [x, y, width, height] in pixels: "
            "four finite numbers, width and height >= 0"
        )
    return [float(v) for v in box]


def _integer(label: str, where: str, record: dict, key: str, what: str) -> int:
    if key not in record:
        raise CocoError(f"{label}: {where}.{key}: missing, expected {what}")
    value = record[key]
    if not _is_int(value):
        raise CocoError(f"{label}: {where}.{key}: {_shown(value)}, expected {what}")
    return value


def _records(label: str, data: dict, key: str, what: str) -> list:
    if key not in data:
        raise CocoError(f"{label}: {key}: missing, expected a list of {what}")
    if not isinstance(data[key], list):
        raise CocoError(f"{label}: {key}: {_kind(data[key])}, expected a list of {what}")
    for i, record in enumerate(data[key]):
        if not isinstance(record, dict):
            raise CocoError(
                f"{label}: {key}[{i}]: {_kind(record)}, expected {what[:-1]} (an object)"
            )
    return data[key]


def read_ground_truth(path: str | Path) -> GroundTruth:
    """Read and validate a COCO ground-truth file.

    Needed: ``images`` (each with an integer ``id``), ``categories`` (integer ``id``, non-empty
    ``name``, both unique) and ``annotations`` (at least one; unique integer ``id``, an
    ``image_id`` of ``images``, a ``category_id`` of ``categories``, ``bbox``). ``iscrowd``
    (0 or 1) defaults to 0 and ``area`` (square pixels, >= 0) to the box's width * height, as
    COCO files normally give them; anything else in a record is kept and not read.

    Raises:
        CocoError: the first problem, naming the file, the record and the field.
    """
    label = str(path)
    expected = "a COCO ground-truth file (a JSON object with images, annotations, categories)"
    data, digest = _load_json(path, expected)
    if not isinstance(data, dict):
        raise CocoError(f"{label}: file: {_kind(data)}, expected {expected}")
    images = _records(label, data, "images", "image records")
    categories = _records(label, data, "categories", "category records")
    annotations = _records(label, data, "annotations", "object annotations")
    image_ids: dict[int, int] = {}
    for i, record in enumerate(images):
        image = _integer(label, f"images[{i}]", record, "id", "an integer image id")
        if image in image_ids:
            raise CocoError(
                f"{label}: images[{i}].id: {image} repeats images[{image_ids[image]}].id, "
                "expected unique image ids"
            )
        image_ids[image] = i
    names: dict[int, str] = {}
    where_name: dict[str, int] = {}
    for i, record in enumerate(categories):
        category = _integer(label, f"categories[{i}]", record, "id", "an integer category id")
        name = record.get("name")
        if not isinstance(name, str) or not name.strip():
            raise CocoError(
                f"{label}: categories[{i}].name: "
                + ("missing" if "name" not in record else _shown(name))
                + ", expected a non-empty string"
            )
        if category in names:
            raise CocoError(
                f"{label}: categories[{i}].id: {category} repeats the id of category "
                f"{names[category]!r}, expected unique category ids"
            )
        if name in where_name:
            raise CocoError(
                f"{label}: categories[{i}].name: {name!r} repeats categories[{where_name[name]}]"
                ".name, expected unique category names"
            )
        names[category], where_name[name] = name, i
    if not annotations:
        raise CocoError(f"{label}: annotations: empty, expected at least one object annotation")
    seen: dict[int, int] = {}
    columns: dict[str, list] = {"image_id": [], "category_id": [], "bbox": [], "area": []}
    crowd = []
    for i, record in enumerate(annotations):
        where = f"annotations[{i}]"
        ann = _integer(label, where, record, "id", "an integer annotation id")
        if ann in seen:
            raise CocoError(
                f"{label}: {where}.id: {ann} repeats annotations[{seen[ann]}].id, expected "
                "unique annotation ids"
            )
        seen[ann] = i
        image = _integer(label, where, record, "image_id", "the id of an image of this file")
        if image not in image_ids:
            raise CocoError(
                f"{label}: {where}.image_id: {image} is not an image of this file, expected "
                f"the id of one of its {len(image_ids)} images"
            )
        category = _integer(label, where, record, "category_id", "a category id of this file")
        if category not in names:
            raise CocoError(
                f"{label}: {where}.category_id: {category} is not a category of this file, "
                f"expected one of its {len(names)} category ids"
            )
        box = _bbox(label, where, record)
        area = record.get("area", box[2] * box[3])
        if not (_is_number(area) and area >= 0):
            raise CocoError(
                f"{label}: {where}.area: {_shown(area)}, expected square pixels, a number >= 0"
            )
        iscrowd = record.get("iscrowd", 0)
        if iscrowd not in (0, 1) or not isinstance(iscrowd, int):
            raise CocoError(
                f"{label}: {where}.iscrowd: {_shown(iscrowd)}, expected 0 or 1 (1: a crowd region)"
            )
        columns["image_id"].append(image)
        columns["category_id"].append(category)
        columns["bbox"].append(box)
        columns["area"].append(float(area))
        crowd.append(bool(iscrowd))
    return GroundTruth(
        path=label,
        sha256=digest,
        image_ids=tuple(image_ids),
        categories=names,
        annotations=tuple(annotations),
        image_id=np.array(columns["image_id"], dtype=np.int64),
        category_id=np.array(columns["category_id"], dtype=np.int64),
        bbox=np.array(columns["bbox"], dtype=float).reshape(-1, 4),
        area=np.array(columns["area"], dtype=float),
        iscrowd=np.array(crowd, dtype=bool),
    )


def read_detection_records(
    path: str | Path, ground_truth: GroundTruth, *, fields: Sequence[str] = ()
) -> Detections:
    """Read and validate a COCO results file against its ground truth.

    Every record needs an ``image_id`` of the ground truth's images, an integer
    ``category_id``, a ``bbox`` and a finite ``score``, plus a finite number in each of
    ``fields`` (a rule's score or objectness fields). A record's own ``id`` is not read: records
    are named by their 0-based position in the list, ``[i]``.

    Raises:
        CocoError: the first problem, naming the file, the record and the field (for
            detections on images the ground truth lacks, also how many there are).
    """
    label = str(path)
    expected = (
        "a JSON list of detection records (the COCO results format: "
        '[{"image_id", "category_id", "bbox", "score"}, ...])'
    )
    data, digest = _load_json(path, expected)
    if not isinstance(data, list):
        raise CocoError(f"{label}: file: {_kind(data)}, expected {expected}")
    if not data:
        raise CocoError(f"{label}: file: no detection records, expected at least one")
    known_images = set(ground_truth.image_ids)
    columns: dict[str, list] = {"image_id": [], "category_id": [], "bbox": [], "score": []}
    strangers = []
    for i, record in enumerate(data):
        where = f"[{i}]"
        if not isinstance(record, dict):
            raise CocoError(
                f"{label}: {where}: {_kind(record)}, expected a detection record (an object)"
            )
        image = _integer(label, where, record, "image_id", "the id of an image of the ground truth")
        if image not in known_images:
            strangers.append((i, image))
        columns["image_id"].append(image)
        columns["category_id"].append(
            _integer(label, where, record, "category_id", "an integer category id")
        )
        columns["bbox"].append(_bbox(label, where, record))
        for key in ("score", *fields):
            if key not in record:
                raise CocoError(f"{label}: {where}.{key}: missing, expected a finite number")
            if not _is_number(record[key]):
                raise CocoError(
                    f"{label}: {where}.{key}: {_shown(record[key])}, expected a finite number"
                )
        columns["score"].append(float(record["score"]))
    if strangers:
        (i, image), more = strangers[0], len(strangers) - 1
        raise CocoError(
            f"{label}: [{i}].image_id: {image} is not an image of {ground_truth.path}, expected "
            f"the id of one of its {len(known_images)} images"
            + (f" ({more} more detections on images it lacks)" if more else "")
        )
    return Detections(
        path=label,
        sha256=digest,
        records=tuple(data),
        image_id=np.array(columns["image_id"], dtype=np.int64),
        category_id=np.array(columns["category_id"], dtype=np.int64),
        bbox=np.array(columns["bbox"], dtype=float).reshape(-1, 4),
        score=np.array(columns["score"], dtype=float),
    )


def _evaluator(coco_gt, coco_dt, ignored_categories: Collection[int]):
    """COCOeval whose objects of ``ignored_categories`` are ignore regions (not crowds)."""
    from pycocotools.cocoeval import COCOeval

    class OpenSetEval(COCOeval):
        def _prepare(self) -> None:
            super()._prepare()
            for (_, category), objects in self._gts.items():
                if category in ignored_categories:
                    for obj in objects:
                        obj["ignore"] = 1

    return OpenSetEval(coco_gt, coco_dt, iouType="bbox")


def match(
    ground_truth: GroundTruth,
    detections: Detections,
    *,
    iou: float = DEFAULT_IOU,
    score_floor: float = DEFAULT_SCORE_FLOOR,
    ignore_category_ids: Collection[int] = (),
) -> Matching:
    """Match detections to objects by pycocotools' COCOeval, class-agnostic, at one IoU.

    Detections with score < ``score_floor`` are dropped first. COCOeval then runs with
    ``useCats = 0``, ``iouThrs = [iou]``, area range 'all', ``maxDets`` covering every kept
    detection and ``catIds`` holding every ground-truth and detection category (with
    ``useCats = 0`` COCOeval still drops detections whose category is not in ``catIds``); the
    result is read from its per-image ``dtMatches``, ``dtIgnore``, ``gtMatches`` and
    ``gtIgnore``. Objects of ``ignore_category_ids`` are ignore regions like crowds, but keep
    ordinary IoU and one match each.

    Args:
        ground_truth: the objects.
        detections: the detections, on images of ``ground_truth``.
        iou: IoU threshold in (0, 1]; a match needs IoU >= it (COCOeval caps it at 1 - 1e-10).
        score_floor: detections scoring below it take no part.
        ignore_category_ids: ground-truth categories whose objects are ignore regions.
    """
    from pycocotools.coco import COCO

    n_objects, n_detections = ground_truth.image_id.size, detections.score.size
    kept = np.flatnonzero(detections.score >= score_floor)
    detection_object = np.full(n_detections, BELOW_FLOOR, dtype=np.int64)
    _, per_image = np.unique(detections.image_id[kept], return_counts=True)
    max_dets = int(per_image.max()) if kept.size else 0
    if kept.size == 0:  # COCOeval needs a detection; nothing matched, only ignore flags
        ignored = ground_truth.iscrowd | np.isin(
            ground_truth.category_id, list(ignore_category_ids)
        )
        object_detection = np.where(ignored, IGNORED, UNMATCHED).astype(np.int64)
        return Matching(detection_object, object_detection, max_dets, iou, score_floor)
    dataset = {
        "images": [{"id": image} for image in ground_truth.image_ids],
        "categories": [{"id": c, "name": n} for c, n in ground_truth.categories.items()],
        "annotations": [
            {
                "id": k + 1,
                "image_id": int(ground_truth.image_id[k]),
                "category_id": int(ground_truth.category_id[k]),
                "bbox": ground_truth.bbox[k].tolist(),
                "area": float(ground_truth.area[k]),
                "iscrowd": int(ground_truth.iscrowd[k]),
            }
            for k in range(n_objects)
        ],
    }
    results = [
        {
            "image_id": int(detections.image_id[j]),
            "category_id": int(detections.category_id[j]),
            "bbox": detections.bbox[j].tolist(),
            "score": float(detections.score[j]),
        }
        for j in kept
    ]
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        coco_gt = COCO()
        coco_gt.dataset = dataset
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(results)
        evaluator = _evaluator(coco_gt, coco_dt, set(ignore_category_ids))
        params = evaluator.params
        params.useCats = 0
        params.iouThrs = np.array([float(iou)])
        params.areaRng, params.areaRngLbl = [list(AREA_ALL)], ["all"]
        params.maxDets = [max_dets]
        params.catIds = sorted(
            set(ground_truth.categories) | set(detections.category_id[kept].tolist())
        )
        evaluator.evaluate()
    evaluated = np.zeros(n_detections, dtype=bool)
    object_detection = np.full(n_objects, BELOW_FLOOR, dtype=np.int64)  # none is: a sentinel
    for record in evaluator.evalImgs:
        if record is None:
            continue
        for dt_id, gt_id, ignored in zip(
            record["dtIds"], record["dtMatches"][0], record["dtIgnore"][0]
        ):
            j = kept[dt_id - 1]
            evaluated[j] = True
            if ignored:
                detection_object[j] = IGNORED
            else:
                detection_object[j] = int(gt_id) - 1 if gt_id > 0 else UNMATCHED
        for gt_id, dt_id, ignored in zip(
            record["gtIds"], record["gtMatches"][0], record["gtIgnore"]
        ):
            if ignored:
                object_detection[gt_id - 1] = IGNORED
            else:
                object_detection[gt_id - 1] = kept[int(dt_id) - 1] if dt_id > 0 else UNMATCHED
    if not evaluated[kept].all() or np.any(object_detection == BELOW_FLOOR):
        raise RuntimeError("COCOeval left detections or objects unevaluated")  # never silently
    return Matching(detection_object, object_detection, max_dets, iou, score_floor)


def _category_names(
    ground_truth: GroundTruth, option: str, names: Sequence[str]
) -> tuple[int, ...]:
    ids = {name: category for category, name in ground_truth.categories.items()}
    for name in names:
        if name not in ids:
            listed = sorted(ids)
            shown = ", ".join(listed[:_SHOWN]) + (
                f" and {len(listed) - _SHOWN} more" if len(listed) > _SHOWN else ""
            )
            raise CocoError(
                f"{option}: {name!r} is not a category of {ground_truth.path}, expected one "
                f"of its category names ({shown})",
                option=option,
            )
    return tuple(ids[name] for name in names)


def true_classes(
    ground_truth: GroundTruth,
    *,
    known: Sequence[str],
    unknown: Sequence[str],
    ignore: Sequence[str] = (),
) -> dict[int, int]:
    """Ground-truth category id -> true-class index (TRUE_CLASSES order), or IGNORED.

    Every name must be a category of the ground truth and in one list only, and every category
    with an object (an annotation other than a crowd region) must be in one of the lists (a
    category without objects changes nothing and may be left out). Crowd regions are ignore
    regions whatever their category.

    Raises:
        CocoError: an unknown or repeated name (``option`` set), or categories with objects
            left out (naming the file).
    """
    lists = {"--known": known, "--unknown": unknown, "--ignore": ignore}
    where: dict[str, str] = {}
    for option, names in lists.items():
        for name in names:
            if name in where:
                same = "twice" if where[name] == option else f"also in {where[name]}"
                raise CocoError(
                    f"{option}: {name!r} is {same}, expected each category in one of --known, "
                    "--unknown, --ignore",
                    option=option,
                )
            where[name] = option
    classes: dict[int, int] = {}
    for option, value in (("--known", _ID), ("--unknown", _OOD), ("--ignore", IGNORED)):
        for category in _category_names(ground_truth, option, lists[option]):
            classes[category] = value
    regular = ground_truth.category_id[~ground_truth.iscrowd]  # crowds are ignored anyway
    used, counts = np.unique(regular, return_counts=True)
    left = [
        (ground_truth.categories[int(c)], int(n)) for c, n in zip(used, counts) if c not in classes
    ]
    if left:
        shown = ", ".join(f"{name!r} ({n} objects)" for name, n in left[:_SHOWN])
        if len(left) > _SHOWN:
            shown += f" and {len(left) - _SHOWN} more"
        raise CocoError(
            f"{ground_truth.path}: categories: {shown} in neither --known nor --unknown, "
            "expected each category with objects in one of them or in --ignore"
        )
    return classes


def _predicted_category(ground_truth: GroundTruth, option: str, value: str) -> int:
    """A rule (a) category: a ground-truth category name, else an integer category id."""
    for category, name in ground_truth.categories.items():
        if name == value:
            return category
    try:
        return int(value)
    except ValueError:
        raise CocoError(
            f"{option}: {value!r} is neither a category name of {ground_truth.path} nor an "
            "integer category_id, expected the detector's own category (a name or an id)",
            option=option,
        ) from None


def _label_of_category(
    ground_truth: GroundTruth,
    known_ids: Sequence[int],
    unknown_category: str | None,
    background_category: str | None,
) -> tuple[dict[int, int], str]:
    """Rule (a): detection category id -> label index, and the text saying so."""
    labels = dict.fromkeys(known_ids, THREE_WAY_LABELS.index("id"))
    text = "predicted label from each detection's category_id: a --known category -> id"
    for option, value, label in (
        ("--unknown-category", unknown_category, "ood"),
        ("--background-category", background_category, "bg"),
    ):
        if value is None:
            continue
        category = _predicted_category(ground_truth, option, value)
        if category in labels:
            taken = THREE_WAY_LABELS[labels[category]]
            raise CocoError(
                f"{option}: {value!r} (category_id {category}) already predicts {taken}, "
                "expected a category of its own",
                option=option,
            )
        labels[category] = THREE_WAY_LABELS.index(label)
        named = category in ground_truth.categories and ground_truth.categories[category] == value
        text += f", {value!r} (category_id {category})" if named else f", category_id {category}"
        text += f" -> {label}"
    return labels, text


def _range_value(label: str, where: str, record: dict, field: str, reach_m: float) -> float:
    value = record.get(field)
    if not (_is_number(value) and 0 <= value <= reach_m):
        shown = "missing" if field not in record else _shown(value)
        raise CocoError(
            f"{label}: {where}.{field}: {shown}, expected a distance in [0, {reach_m:g}] m "
            "(the span of --range-bins)"
        )
    return float(value)


def _features(
    rule: Rule,
    detections: Detections,
    rows: np.ndarray,
    n_missed: int,
    category_labels: dict[int, int],
) -> tuple[np.ndarray, tuple[str, ...]]:
    """What the rule reads, per detection row then per missed row (never read), and labels."""
    if isinstance(rule, NoveltyRecall):
        scores = [[detections.records[j][f] for f in rule.columns] for j in rows]
        features = np.vstack([np.array(scores, dtype=float), np.zeros((n_missed, 3))])
        return features, THREE_WAY_LABELS
    if isinstance(rule, ObjectnessThreshold):
        values = np.array([detections.records[j][rule.column] for j in rows], dtype=float)
        return np.concatenate([values, np.zeros(n_missed)]), TWO_CLASS_LABELS
    values = [category_labels[int(detections.category_id[j])] for j in rows]
    return np.array(values + [-1] * n_missed, dtype=np.int64), THREE_WAY_LABELS


def _ranges(
    ground_truth: GroundTruth,
    detections: Detections,
    rows: np.ndarray,
    objects: np.ndarray,
    missed: np.ndarray,
    field: str,
    edges_m: Sequence[float],
) -> np.ndarray:
    """Distances in metres per row, in row order, each within [0, last edge].

    A matched detection's and a missed object's come from the object's annotation, a bg
    detection's (it has no object) from its own record.
    """
    reach = float(edges_m[-1])
    values = []
    for j, obj in zip(rows, objects):
        if obj >= 0:
            where = (ground_truth.path, f"annotations[{obj}]", ground_truth.annotations[obj])
        else:
            where = (detections.path, f"[{j}]", detections.records[j])
        values.append(_range_value(*where, field, reach))
    for k in missed:
        where = (ground_truth.path, f"annotations[{k}]", ground_truth.annotations[k])
        values.append(_range_value(*where, field, reach))
    return np.array(values, dtype=float)


def read_coco(
    ground_truth_path: str | Path,
    detections_path: str | Path,
    rule: Rule,
    *,
    known: Sequence[str],
    unknown: Sequence[str],
    ignore: Sequence[str] = (),
    iou: float = DEFAULT_IOU,
    score_floor: float = DEFAULT_SCORE_FLOOR,
    unknown_category: str | None = None,
    background_category: str | None = None,
    range_field: str | None = None,
    range_bins_m: Sequence[float] | None = None,
) -> CocoTable:
    """Read, validate and match two COCO files into the rows of a detection table.

    Args:
        ground_truth_path: the COCO ground-truth file.
        detections_path: the COCO results file of the detector on the same images.
        rule: how labels are obtained: ``PredictedLabels`` (rule (a): each detection's
            category, mapped with ``unknown_category`` / ``background_category``),
            ``NoveltyRecall`` (its ``columns`` are detection fields) or ``ObjectnessThreshold``
            (its ``column`` is a detection field, e.g. ``score``).
        known: ground-truth category names whose objects are true class id.
        unknown: category names whose objects are true class ood.
        ignore: category names whose objects are ignore regions.
        iou: IoU threshold of a match, in (0, 1].
        score_floor: detections with score < it are dropped before matching.
        unknown_category: rule (a): the detector's own unknown output (a category name of the
            ground truth, or an integer category_id), which predicts ood.
        background_category: rule (a): the detector's own background output, predicts bg.
        range_field: a field holding the distance in metres: of a matched or missed object in
            its annotation, of a bg row (no object) in the detection record.
        range_bins_m: the range-bin edges (with ``range_field``).

    Raises:
        CocoError: one line: the file (record, field) or the option at fault, and what was
            expected; also when a true class (or, with bins, a class in a bin) has no
            detection, or when no detection reaches the score floor.
    """
    if (range_field is None) != (range_bins_m is None):
        raise ValueError("range_field and range_bins_m go together")
    ground_truth = read_ground_truth(ground_truth_path)
    classes = true_classes(ground_truth, known=known, unknown=unknown, ignore=ignore)
    if isinstance(rule, NoveltyRecall):
        fields = rule.columns
    elif isinstance(rule, ObjectnessThreshold):
        fields = (rule.column,)
    else:
        fields = ()
    detections = read_detection_records(detections_path, ground_truth, fields=fields)
    dt_label = detections.path
    kept = detections.score >= score_floor
    if not kept.any():
        raise CocoError(
            f"{dt_label}: score: no detection scores >= the score floor {score_floor:g} "
            f"(of {kept.size} detections; best {detections.score.max():g}), expected at least one"
        )
    predicted_text, category_labels = "", {}
    if isinstance(rule, PredictedLabels):
        known_ids = [c for c, v in classes.items() if v == _ID]
        category_labels, predicted_text = _label_of_category(
            ground_truth, known_ids, unknown_category, background_category
        )
        strays = np.flatnonzero(kept & ~np.isin(detections.category_id, list(category_labels)))
        if strays.size:
            j = int(strays[0])
            category = int(detections.category_id[j])
            name = ground_truth.categories.get(category)
            named = f" ({name!r})" if name is not None else ""
            raise CocoError(
                f"{dt_label}: [{j}].category_id: {category}{named} predicts no label, expected "
                "a --known category, the --unknown-category or the --background-category"
                + (f" ({strays.size - 1} more detections)" if strays.size > 1 else "")
            )
    ignored_ids = [c for c, v in classes.items() if v == IGNORED]
    matching = match(
        ground_truth, detections, iou=iou, score_floor=score_floor, ignore_category_ids=ignored_ids
    )
    rows_d = np.flatnonzero(matching.detection_object >= UNMATCHED)
    objects_d = matching.detection_object[rows_d]
    missed_g = np.flatnonzero(matching.object_detection == UNMATCHED)
    object_class = np.array(
        [classes.get(int(c), IGNORED) for c in ground_truth.category_id], dtype=np.int64
    )
    true_d = np.where(objects_d >= 0, object_class[np.maximum(objects_d, 0)], _BG)
    true = np.concatenate([true_d, object_class[missed_g]])
    missed = np.concatenate([np.zeros(rows_d.size, bool), np.ones(missed_g.size, bool)])
    images = np.concatenate([detections.image_id[rows_d], ground_truth.image_id[missed_g]])
    if np.any(true < 0):  # an object of an ignored category is an ignore region
        raise RuntimeError("a row of an ignored category")
    absent = [c for i, c in enumerate(TRUE_CLASSES) if not np.any(true_d == i)]
    if absent:
        what = {
            "id": f"a detection matching an object of --known {', '.join(known)}",
            "ood": f"a detection matching an object of --unknown {', '.join(unknown)}",
            "bg": "a detection matching no object",
        }[absent[0]]
        raise CocoError(
            f"{dt_label}: matching: no detection of true class {absent[0]!r} ({what}) at "
            f"IoU >= {iou:g} among the {int(kept.sum())} detections with score >= "
            f"{score_floor:g}, expected at least one per true class (id, ood, bg)"
        )
    features, labels = _features(rule, detections, rows_d, missed_g.size, category_labels)
    ranges_m = None
    if range_field is not None:
        ranges_m = _ranges(ground_truth, detections, rows_d, objects_d, missed_g, range_field,
                           range_bins_m)  # fmt: skip
        bins = range_bins(range_bins_m, ranges_m)[: rows_d.size]
        for k in range(len(range_bins_m) - 1):
            for i, c in enumerate(TRUE_CLASSES):
                if not np.any((true_d == i) & (bins == k)):
                    raise CocoError(
                        f"{dt_label}: {range_field}: no detection of true class {c!r} in the "
                        f"bin [{range_bins_m[k]:g}, {range_bins_m[k + 1]:g}] m, expected at "
                        "least one per true class and bin (wider --range-bins)"
                    )
    table = DetectionTable(
        true=true,
        features=features,
        labels=labels,
        missed=missed,
        ranges_m=ranges_m,
        range_bins_m=None if range_bins_m is None else tuple(float(e) for e in range_bins_m),
    )
    return CocoTable(
        table=table,
        images=images,
        ground_truth=ground_truth,
        detections=detections,
        matching=matching,
        known=tuple(known),
        unknown=tuple(unknown),
        ignore=tuple(ignore),
        predicted=predicted_text,
    )


def estimate_coco(
    coco: CocoTable,
    rule: Rule,
    *,
    n_bootstrap: int = DEFAULT_BOOTSTRAP,
    rng: int | np.random.Generator = 0,
) -> Estimate:
    """from-detections' estimate of the rows, bootstrapped by image, with the matching's rule.

    The counts, detection probabilities and binned rows are exactly ``estimate``'s on the same
    rows; the intervals come from resampling the images that hold rows (each with all its
    detections and missed objects). The returned ``rule`` says how the rows were made
    (matching, classes, score floor) and then how labels were obtained.

    Raises:
        DetectionTableError: too few images hold some true class (or bin) to bootstrap.
    """
    table = coco.table
    result = estimate(
        table.true, table.features, rule, labels=table.labels, n_bootstrap=n_bootstrap,
        rng=rng, missed=table.missed, ranges_m=table.ranges_m,
        range_bins_m=table.range_bins_m, groups=coco.images, group_noun="image",
    )  # fmt: skip
    labels_text = result.rule
    if isinstance(rule, PredictedLabels):
        generic = f"predicted labels from column {rule.column!r}"
        if not labels_text.startswith(generic):
            raise RuntimeError("estimate's description of rule (a) changed")
        labels_text = coco.predicted + labels_text[len(generic) :]
    return dataclasses.replace(result, rule=f"{matching_text(coco)}; {labels_text}")


def matching_text(coco: CocoTable) -> str:
    """One paragraph: how detections and objects became rows (for the provenance's rule)."""
    m = coco.matching
    try:
        version = f"pycocotools {metadata.version('pycocotools')}"
    except metadata.PackageNotFoundError:
        version = "pycocotools"
    ignored = f"; --ignore {', '.join(coco.ignore)}" if coco.ignore else ""
    return (
        f"class-agnostic matching by {version} COCOeval (useCats = 0, bbox IoU >= {m.iou:g}, "
        f"area range all, maxDets {m.max_dets}: every detection), greedy by score, crowd "
        "regions and objects of --ignore categories as ignore regions; detections with score "
        f"< {m.score_floor:g} dropped first ({coco.below_floor} of {m.detection_object.size}), "
        f"{coco.ignored_detections} on ignore regions left out; true class id: an object of "
        f"--known {', '.join(coco.known)}, ood: of --unknown {', '.join(coco.unknown)}"
        f"{ignored}; bg: a detection matching no object; missed: an object no detection matched"
    )


def provenance_table(result: Estimate, coco: CocoTable, command: str) -> dict[str, str | int]:
    """The [provenance] table (kind "detections") of a model built from two COCO files.

    ``source`` names both files and ``sha256`` holds both digests; ``note`` records the
    command with every option, defaults included, so the file says how to rebuild it.
    """
    gt, dt = coco.ground_truth, coco.detections
    table: dict[str, str | int] = {
        "kind": "detections",
        "source": f"{gt.path} (COCO ground truth) and {dt.path} (COCO detections)",
        "sha256": f"ground truth {gt.sha256}, detections {dt.sha256}",
        "rows_used": result.rows_used,
        "rule": result.rule,
    }
    if result.bootstrap:
        table["bootstrap"] = result.bootstrap
    table["note"] = f"built by: {command}"
    return table
