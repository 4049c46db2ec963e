"""``navsim perception``: list, show and validate model files; build one from detections."""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
from pathlib import Path

import numpy as np

from navsim.cli.argtypes import (
    EXIT_USAGE,
    UsageError,
    check_output,
    non_negative_int,
    positive_float,
)
from navsim.cli.outputs import check_output_file
from navsim.config import TRUE_CLASSES
from navsim.perception import library
from navsim.perception.detections import (
    DEFAULT_BOOTSTRAP,
    DetectionTableError,
    NoveltyRecall,
    ObjectnessThreshold,
    PredictedLabels,
    estimate,
    provenance_table,
    read_detections,
    to_model,
)
from navsim.perception.files import (
    NAME_PATTERN,
    ModelFile,
    ModelFileError,
    format_model_file,
    write_model_file,
)
from navsim.perception.model import (
    DEFAULT_DIRICHLET_PRIOR,
    bin_edges_problem,
    class_recall,
    macro_f1,
)


def add_parser(subparsers) -> None:
    """Register ``perception`` and its actions on the top-level subparsers."""
    perception = subparsers.add_parser(
        "perception",
        help="list, show, validate perception models; build one from detections",
        description=(
            "Perception models are TOML files: a label set, one row per true class (id, ood, bg) "
            "as probabilities or counts, and the label -> clearance policy. Refer to one by "
            "name (shipped, or user models in $NAVSIM_MODELS, default ./models) or by path."
        ),
    )
    perception.set_defaults(handler=lambda args: _print_help(perception))
    actions = perception.add_subparsers(dest="perception_command", metavar="ACTION")

    listing = actions.add_parser("list", help="the shipped and user models, one line each")
    listing.set_defaults(handler=_list)

    show = actions.add_parser(
        "show", help="matrix, row sums, per-class recall, macro-F1 and policy of one model"
    )
    show.add_argument("model", metavar="NAME|PATH")
    show.set_defaults(handler=_show)

    validate = actions.add_parser("validate", help="check model files: exit 0, or 2 with reasons")
    validate.add_argument("paths", nargs="+", metavar="PATH")
    validate.set_defaults(handler=_validate)

    build = actions.add_parser(
        "from-detections",
        help="build a model (counts, probabilities, 95%% intervals) from a per-detection CSV",
        description=(
            "Build a model from a per-detection CSV table with a column of true classes (id, "
            "ood, bg) and (a) a column of predicted labels (default), (b) one score column per "
            "label with --novelty-recall R: add the smallest offset to the ood score at which "
            "ood recall reaches R, then argmax, or (c) an objectness column with --threshold T "
            "(a two-class object/none model). Under (a), rows labelled 'missed' are objects "
            "the detector did not find: they give the detection probability per true class. "
            "--range-column with --range-bins also bins the counts (and detection) by range."
        ),
    )
    build.add_argument("table", metavar="TABLE.csv")
    build.add_argument("--out", required=True, metavar="MODEL.toml", help="the model file")
    build.add_argument("--name", help="model name (default: the stem of --out)")
    build.add_argument("--description", help="one line describing the model")
    build.add_argument("--true-column", default="true", help="true classes (default: true)")
    build.add_argument(
        "--predicted-column", default="predicted", help="rule (a): labels (default: predicted)"
    )
    _add_rules(
        build, "column", score_help="rule (b): score columns (default: score_id score_ood "
        "score_bg)", objectness="objectness", objectness_help="rule (c): (default: objectness)",
    )  # fmt: skip
    _add_estimate_options(build)
    _add_range(
        build, "column", "distance of each row's object in metres: also write range-binned "
        "rows (and detection probabilities) over --range-bins",
    )  # fmt: skip
    build.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    build.set_defaults(handler=_from_detections)
    _add_from_coco(actions)

    collapsing = actions.add_parser(
        "collapse",
        help="the two-class detector a three-way model would be without the bg/unknown split",
        description=(
            "Write the two-class (object / none) model of the same detector: object = id + ood, "
            "none = bg, summed per true class (counts likewise), with one class-agnostic "
            "clearance for every object and provenance kind 'derived' naming the source model "
            "and the rule."
        ),
    )
    collapsing.add_argument("model", metavar="MODEL", help="a three-way model: name or path")
    collapsing.add_argument("--out", required=True, metavar="FILE.toml", help="the model file")
    collapsing.add_argument("--name", help="model name (default: the stem of --out)")
    collapsing.add_argument("--description", help="one line describing the model")
    collapsing.add_argument(
        "--object-clearance",
        type=_object_clearance,
        default="two-class",
        metavar="CHOICE|M",
        help="clearance of an object: two-class (the paper's class-agnostic 12 m, default), "
        "source-ood / source-id (the source model's clearance for that label), or metres",
    )
    collapsing.add_argument("--force", action="store_true", help="overwrite an existing --out")
    collapsing.set_defaults(handler=_collapse)


def _add_estimate_options(build: argparse.ArgumentParser, what: str = "") -> None:
    """--bootstrap, --seed, --sample and --prior: how from-detections and from-coco estimate."""
    build.add_argument(
        "--bootstrap",
        type=_resamples,
        default=DEFAULT_BOOTSTRAP,
        metavar="B",
        help=f"resamples{what} for the 95%% intervals, 0 for none, at most {MAX_BOOTSTRAP:,} "
        f"(default: {DEFAULT_BOOTSTRAP})",
    )
    build.add_argument(
        "--seed", type=non_negative_int, default=0, help="bootstrap seed (default: 0)"
    )
    build.add_argument(
        "--sample",
        choices=("fixed", "dirichlet"),
        default="fixed",
        help="per-episode matrix: the estimate, or a draw from the counts' Dirichlet posterior",
    )
    build.add_argument(
        "--prior",
        type=positive_float,
        help=f"Dirichlet concentration per count (default: {DEFAULT_DIRICHLET_PRIOR:g})",
    )


def _add_from_coco(actions) -> None:
    from navsim.perception.coco import DEFAULT_IOU, DEFAULT_SCORE_FLOOR

    build = actions.add_parser(
        "from-coco",
        help="build a model from a detector's COCO ground-truth and detections files",
        description=(
            "Match a COCO results file to its COCO ground truth with pycocotools' COCOeval, "
            "class-agnostic (useCats = 0), greedy by score, at --iou, after dropping "
            "detections below --score-floor; crowd regions and objects of --ignore categories "
            "are ignore regions. A detection matched to an object of a --known category is "
            "true class id, of an --unknown category ood; a detection matching nothing is bg; "
            "an object nothing matched is missed (the detection probability). Labels: (a) each "
            "detection's category (known -> id, --unknown-category -> ood, "
            "--background-category -> bg; default), (b) score fields with --novelty-recall R, "
            "or (c) an objectness field with --threshold T (a two-class model). Intervals "
            "resample images. See docs/from-coco.md."
        ),
    )
    build.add_argument("--gt", required=True, metavar="GT.json", help="COCO ground truth")
    build.add_argument(
        "--detections", required=True, metavar="DT.json", help="COCO results (detections)"
    )
    build.add_argument(
        "--known", required=True, type=_names, metavar="CAT,...", help="known categories: id"
    )
    build.add_argument(
        "--unknown",
        required=True,
        type=_names,
        metavar="CAT,...",
        help="unknown categories (held out of training): ood",
    )
    build.add_argument(
        "--ignore",
        type=_names,
        default=(),
        metavar="CAT,...",
        help="categories in neither: their objects are ignore regions",
    )
    build.add_argument("--out", required=True, metavar="MODEL.toml", help="the model file")
    build.add_argument("--name", help="model name (default: the stem of --out)")
    build.add_argument("--description", help="one line describing the model")
    build.add_argument(
        "--iou",
        type=_iou,
        default=DEFAULT_IOU,
        metavar="T",
        help=f"IoU a match needs, in (0, 1] (default: {DEFAULT_IOU:g})",
    )
    build.add_argument(
        "--score-floor",
        type=_number_arg,
        default=DEFAULT_SCORE_FLOOR,
        metavar="S",
        help="drop detections with score < S before matching "
        f"(default: the paper's {DEFAULT_SCORE_FLOOR:g})",
    )
    build.add_argument(
        "--unknown-category",
        metavar="CAT|ID",
        help="rule (a): the detector's own unknown output, predicts ood (a name or category_id)",
    )
    build.add_argument(
        "--background-category",
        metavar="CAT|ID",
        help="rule (a): the detector's own background output, predicts bg",
    )
    _add_rules(
        build, "field", score_help="rule (b): detection fields (default: score_id score_ood "
        "score_bg)", objectness="score", objectness_help="rule (c): detection field (default: "
        "score)", objectness_metavar="FIELD",
    )  # fmt: skip
    _add_estimate_options(build, " of the images")
    _add_range(
        build, "field", "distance in metres: of a matched or missed object in its annotation, "
        "of a bg detection in its record; also write range-binned rows over --range-bins",
    )  # fmt: skip
    build.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    build.set_defaults(handler=_from_coco)


def _add_rules(
    build: argparse.ArgumentParser,
    kind: str,
    *,
    score_help: str,
    objectness: str,
    objectness_help: str,
    objectness_metavar: str | None = None,
) -> None:
    """Rules (b) and (c) of from-detections and from-coco, and the ``kind`` they read from.

    ``kind`` is ``column`` (a table's) or ``field`` (a detection record's):
    ``--score-{kind}s`` and ``--objectness-{kind}``.
    """
    rule = build.add_mutually_exclusive_group()
    rule.add_argument(
        "--novelty-recall", type=_recall, metavar="R", help="rule (b): ood recall to reach"
    )
    rule.add_argument(
        "--threshold",
        type=_objectness,
        metavar="T",
        help="rule (c): objectness threshold in [0, 1]",
    )
    build.add_argument(
        f"--score-{kind}s",
        nargs=3,
        default=("score_id", "score_ood", "score_bg"),
        metavar=("ID", "OOD", "BG"),
        help=score_help,
    )
    shown = {} if objectness_metavar is None else {"metavar": objectness_metavar}
    build.add_argument(f"--objectness-{kind}", default=objectness, help=objectness_help, **shown)


def _add_range(build: argparse.ArgumentParser, kind: str, what: str) -> None:
    """``--range-{kind}`` (``what`` it holds) and ``--range-bins``."""
    build.add_argument(f"--range-{kind}", metavar=kind.upper(), help=what)
    build.add_argument(
        "--range-bins",
        type=_edges,
        metavar="E0,E1,...",
        help=f"range-bin edges in metres from 0, e.g. 0,10,20,30 (with --range-{kind})",
    )


MAX_BOOTSTRAP = 100_000
"""Most --bootstrap resamples: 100 times the default, where the Monte Carlo error of a 95%
interval's ends is far below its width. Each resample keeps 8 bytes per (true class, label) and
is one Python-level draw (a refit of the rule under --novelty-recall): 100,000 take about 3 s on
a 200-row table with predicted labels, a billion would need 67 GiB for three labels and hours."""


def _print_help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return EXIT_USAGE


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _number_arg(text: str) -> float:
    value = _number(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _iou(text: str) -> float:
    value = _number(text)
    if not 0 < value <= 1:  # also refuses nan
        raise argparse.ArgumentTypeError(f"expected an IoU in (0, 1], got {text!r}")
    return value


def _names(text: str) -> tuple[str, ...]:
    names = tuple(name.strip() for name in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated category names, e.g. car,truck, got {text!r}"
        )
    return names


def _objectness(text: str) -> float:
    value = _number(text)
    if not 0 <= value <= 1:  # also refuses nan
        raise argparse.ArgumentTypeError(
            f"expected an objectness threshold in [0, 1], got {text!r}"
        )
    return value


def _resamples(text: str) -> int:
    value = non_negative_int(text)
    if value > MAX_BOOTSTRAP:
        raise argparse.ArgumentTypeError(
            f"expected at most {MAX_BOOTSTRAP:,} resamples (0 for none), got {text!r}"
        )
    return value


def _edges(text: str) -> tuple[float, ...]:
    try:
        edges = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated edges in metres, e.g. 0,10,20,30, got {text!r}"
        ) from None
    problem = bin_edges_problem(edges)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
    return edges


def _recall(text: str) -> float:
    value = _number(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"expected a recall in (0, 1], got {text!r}")
    return value


def _object_clearance(text: str) -> str | float:
    from navsim.perception.collapse import OBJECT_CLEARANCES

    if text in OBJECT_CLEARANCES:
        return text
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(
            f"expected one of {', '.join(OBJECT_CLEARANCES)} or metres >= 0, got {text!r}"
        )
    return value


def _list(args: argparse.Namespace) -> int:
    entries = library.catalogue()
    groups = {
        "shipped": f"shipped models ({library.SHIPPED_DIR})",
        "builtin": "built-in models (no file)",
        "user": "user models ("
        + (
            f"{library.USER_MODELS_ENV}={os.environ[library.USER_MODELS_ENV]}"
            if library.USER_MODELS_ENV in os.environ
            else f"./{library.DEFAULT_USER_DIR}; set {library.USER_MODELS_ENV} for others"
        )
        + ")",
    }
    width = max([len(e.name) for e in entries] + [12])
    for origin, title in groups.items():
        members = [e for e in entries if e.origin == origin]
        if not members and origin == "builtin":
            continue
        print(f"{title}:" + ("" if members else " none"))
        for entry in members:
            print(f"  {entry.name:<{width}}  {_summary(entry)}")
    if library.USER_MODELS_ENV in os.environ:
        for folder in library.user_dirs():
            if not folder.is_dir():
                problem = "is not a folder" if folder.exists() else "does not exist"
                print(f"  {library.USER_MODELS_ENV}: {folder} {problem}: no models read from it")
    return 0


def _summary(entry: library.Entry) -> str:
    try:
        loaded = (
            library.builtin_model_file(entry.name)
            if entry.path is None
            else library.read_model_file(entry.path)
        )
    except ModelFileError as exc:
        more = len(exc.messages) - 1
        first = exc.messages[0].removeprefix(f"{entry.path}: ")
        return f"INVALID: {first}" + (f" (and {more} more)" if more else "")
    model = loaded.model
    sample = "dirichlet" if model.sample == "dirichlet" else "fixed"
    text = (
        f"{loaded.kind:<9}  {loaded.provenance.get('kind', ''):<10}  {sample:<9}  "
        f"{model.description}"
    )
    if entry.shadowed_by:
        text += f"  [shadowed by the {entry.shadowed_by} model: use its path]"
    return text


def _read(ref: str) -> ModelFile:
    try:
        return library.read(ref)
    except library.UnknownModelError as exc:
        raise UsageError(f"navsim perception: {exc}") from None
    except ModelFileError as exc:
        raise UsageError(str(exc)) from None


def _show(args: argparse.Namespace) -> int:
    print(format_model(_read(args.model)))
    return 0


def format_model(loaded: ModelFile) -> str:
    """What ``navsim perception show`` prints about one model."""
    model = loaded.model
    where = "built in (no file)" if loaded.path is None else str(loaded.path)
    lines = [
        f"{model.name}  ({loaded.kind}, {where})",
        f"  {model.description}",
        f"  provenance: {model.provenance}",
    ]
    lines += [f"  note: {note}" for note in loaded.notes]
    if model.sample == "dirichlet":
        lines.append(
            f"  sampling: each episode draws every row from Dirichlet(counts + {model.prior:g})"
        )
    else:
        lines.append("  sampling: fixed (every episode uses this matrix)")
    has_counts = model.counts is not None
    recall = class_recall(model)
    width = max(7, *(len(label) + 1 for label in model.labels))
    total_head = "detections" if has_counts else "row sum (as written)"
    lines += [
        "",
        "  true \\ label "
        + "".join(f"{label:>{width}}" for label in model.labels)
        + f"  {'recall':>7}  {total_head}",
    ]
    for i, true_class in enumerate(TRUE_CLASSES):
        cells = "".join(f"{p:>{width}.3f}" for p in model.matrix[i])
        total = loaded.written_sums[i]
        total_text = f"{int(total)}" if has_counts else f"{total:.3f}"
        lines.append(f"  {true_class:<12} {cells}  {recall[i]:>7.3f}  {total_text}")
    if loaded.intervals is not None:
        lines += ["", "  95% intervals " + "".join(f"{label:>17}" for label in model.labels)]
        for i, true_class in enumerate(TRUE_CLASSES):
            cells = "".join(f"{f'[{lo:.3f}, {hi:.3f}]':>17}" for lo, hi in loaded.intervals[i])
            lines.append(f"  {true_class:<14}{cells}")
    lines += _sensing_lines(loaded, width)
    lines += [
        "",
        f"  macro-F1 at equal class shares: {macro_f1(model):.3f}",
        "  policy: "
        + ", ".join(
            f"{label} {'traversable' if c is None else f'{c:g} m'}"
            for label, c in zip(model.labels, model.clearance_m, strict=True)
        ),
    ]
    return "\n".join(lines)


def _bin_names(edges: tuple[float, ...] | None) -> list[str]:
    """Readable range bins: [0, 10) m, ..., [20, 30] m (the last one closed)."""
    if edges is None:
        return ["any range"]
    last = len(edges) - 2
    return [
        f"[{lo:g}, {hi:g}{']' if k == last else ')'} m"
        for k, (lo, hi) in enumerate(zip(edges, edges[1:]))
    ]


def _sensing_lines(loaded: ModelFile, width: int) -> list[str]:
    """The [detection] and [rows_by_range] tables, if the model has them."""
    model = loaded.model
    lines = []
    if model.detection is not None:
        names = _bin_names(model.detection_bins_m)
        column = max(12, *(len(name) + 1 for name in names))
        lines += ["", "  detection    " + "".join(f"{name:>{column}}" for name in names)]
        for i, true_class in enumerate(TRUE_CLASSES):
            cells = "".join(f"{p:>{column}.3f}" for p in model.detection[i])
            lines.append(f"  {true_class:<12} {cells}")
    if model.range_matrices is not None:
        lines += ["", "  rows by range (the sampler draws from these; the matrix above sums up)"]
        for name, matrix in zip(_bin_names(model.range_bins_m), model.range_matrices):
            lines.append(f"  {name:<14}" + "".join(f"{label:>{width}}" for label in model.labels))
            for i, true_class in enumerate(TRUE_CLASSES):
                cells = "".join(f"{p:>{width}.3f}" for p in matrix[i])
                lines.append(f"    {true_class:<10} {cells}")
    return lines


def _validate(args: argparse.Namespace) -> int:
    failed = False
    for ref in args.paths:
        try:
            loaded = library.read(ref)
        except (ModelFileError, library.UnknownModelError) as exc:
            failed = True
            messages = exc.messages if isinstance(exc, ModelFileError) else (f"{ref}: {exc}",)
            for message in messages:
                print(message, file=sys.stderr)
            continue
        extra = "".join(f"; {note}" for note in loaded.notes)
        print(f"{ref}: ok ({loaded.kind}, {loaded.model.sample}{extra})")
    return EXIT_USAGE if failed else 0


def _chosen_rule(args: argparse.Namespace, scores, objectness: str, predicted: str):
    """Rule (b) with --novelty-recall, (c) with --threshold, else (a): where each reads."""
    if args.novelty_recall is not None:
        return NoveltyRecall(args.novelty_recall, tuple(scores))
    if args.threshold is not None:
        return ObjectnessThreshold(args.threshold, objectness)
    return PredictedLabels(predicted)


def _estimate_notes(result, interval: str, range_source: str | None) -> list[str]:
    """The model file's header lines on its intervals, range bins and detection, as present."""
    notes = []
    if result.intervals is not None:
        notes.append(f"[interval95] holds, per entry, the bootstrap 95% interval {interval}.")
    if result.range_counts is not None:
        notes.append(
            f"[counts_by_range] bins the same detections by {range_source} (metres); "
            "the sampler draws from [rows_by_range]."
        )
    if result.detection is not None:
        notes.append("[detection] is detected / (detected + missed) per true class and bin.")
    return notes


def _from_detections(args: argparse.Namespace) -> int:
    out = Path(args.out)
    name = args.name or out.stem
    prefix = "navsim perception from-detections"
    _checked_out(args.out, name, args.force, prefix)
    _check_estimate_options(args, prefix, "--range-column", args.range_column)
    rule = _chosen_rule(args, args.score_columns, args.objectness_column, args.predicted_column)
    try:
        table = read_detections(
            args.table,
            rule,
            true_column=args.true_column,
            range_column=args.range_column,
            range_bins_m=args.range_bins,
        )
    except DetectionTableError as exc:
        raise UsageError(str(exc)) from None
    result = estimate(
        table.true, table.features, rule, labels=table.labels, n_bootstrap=args.bootstrap,
        rng=args.seed, missed=table.missed, ranges_m=table.ranges_m,
        range_bins_m=table.range_bins_m,
    )  # fmt: skip
    labels = table.labels
    model = to_model(
        result,
        name=name,
        description=args.description or f"estimated from the detections in {args.table}",
        sample=args.sample,
        prior=DEFAULT_DIRICHLET_PRIOR if args.prior is None else args.prior,
    )
    detected = result.rows_used - result.missed
    missed = f", {result.missed} missed objects" if result.missed else ""
    header = [
        f"Built by `navsim perception from-detections` from {args.table} "
        f"({detected} detections{missed}).",
        "[counts] is the estimate; [rows] repeats counts / row total for reading.",
    ]
    header += _estimate_notes(result, "of the probability", args.range_column)
    text = format_model_file(
        model,
        provenance=provenance_table(result, args.table),
        intervals=result.intervals,
        detection_intervals=result.detection_intervals,
        range_intervals=result.range_intervals,
        header=header,
    )
    _write_estimate(out, name, text, prefix)
    recall = (
        ""
        if result.novelty_recall is None
        else (f", tau = {result.offset:.6g} (ood recall {result.novelty_recall:.4f})")
    )
    counts = np.asarray(result.counts).sum(axis=1)
    print(
        f"wrote {out}: {len(labels)}-label model {name!r} from {detected} detections "
        f"(id {counts[0]}, ood {counts[1]}, bg {counts[2]}){missed}{recall}"
    )
    return 0


def _check_estimate_options(
    args: argparse.Namespace, prefix: str, range_option: str, range_value: str | None
) -> None:
    """The option pairs from-detections and from-coco refuse (prior, range, Dirichlet)."""
    if args.prior is not None and args.sample != "dirichlet":
        raise UsageError(f"{prefix}: --prior: only meaningful with --sample dirichlet")
    if (range_value is None) != (args.range_bins is None):
        given, needed = (
            (range_option, "--range-bins") if args.range_bins is None
            else ("--range-bins", range_option)
        )  # fmt: skip
        raise UsageError(f"{prefix}: {given}: expected {needed} as well")
    if range_value is not None and args.sample == "dirichlet":
        raise UsageError(
            f"{prefix}: --sample: range-binned rows are fixed, expected --sample fixed with "
            f"{range_option}"
        )


def _write_estimate(out: Path, name: str, text: str, prefix: str) -> None:
    """Write a built model file; warn when its name is also a shipped or built-in model's."""
    try:
        write_model_file(out, text)
    except ModelFileError as exc:
        raise UsageError(str(exc)) from None
    taken = {e.name: e.origin for e in library.catalogue() if e.origin != "user"}
    if name in taken:
        print(
            f"{prefix}: warning: {name!r} is also the name of a {taken[name]} model, which that "
            f"name keeps meaning: use this model by its path, {out} (or rebuild it with --name)",
            file=sys.stderr,
        )


def _from_coco(args: argparse.Namespace) -> int:
    from navsim.perception.coco import CocoError, estimate_coco, read_coco
    from navsim.perception.coco import provenance_table as coco_provenance

    out = Path(args.out)
    name = args.name or out.stem
    prefix = "navsim perception from-coco"
    _checked_out(args.out, name, args.force, prefix)
    _check_estimate_options(args, prefix, "--range-field", args.range_field)
    rule = _chosen_rule(args, args.score_fields, args.objectness_field, "category_id")
    for option, value in (
        ("--unknown-category", args.unknown_category),
        ("--background-category", args.background_category),
    ):
        if value is not None and not isinstance(rule, PredictedLabels):
            raise UsageError(
                f"{prefix}: {option}: only meaningful with rule (a), the detection's category "
                "(not with --novelty-recall or --threshold)"
            )
    try:
        coco = read_coco(
            args.gt, args.detections, rule, known=args.known, unknown=args.unknown,
            ignore=args.ignore, iou=args.iou, score_floor=args.score_floor,
            unknown_category=args.unknown_category,
            background_category=args.background_category, range_field=args.range_field,
            range_bins_m=args.range_bins,
        )  # fmt: skip
        result = estimate_coco(coco, rule, n_bootstrap=args.bootstrap, rng=args.seed)
    except CocoError as exc:
        raise UsageError(f"{prefix}: {exc}" if exc.option else str(exc)) from None
    except DetectionTableError as exc:
        raise UsageError(f"{prefix}: {exc}") from None
    model = to_model(
        result,
        name=name,
        description=args.description
        or f"estimated from the COCO detections {args.detections} on {args.gt}",
        sample=args.sample,
        prior=DEFAULT_DIRICHLET_PRIOR if args.prior is None else args.prior,
    )
    detected = result.rows_used - result.missed
    images = len(coco.ground_truth.image_ids)
    missed = f", {result.missed} missed objects" if result.missed else ""
    header = [
        f"Built by `navsim perception from-coco` from {args.gt} (ground truth, {images} images)",
        f"and {args.detections} ({detected} detections as rows{missed}).",
        "[counts] is the estimate; [rows] repeats counts / row total for reading; the",
        "provenance's rule says how detections were matched and labelled, its note the command.",
    ]
    header += _estimate_notes(result, "(images resampled)", args.range_field)
    text = format_model_file(
        model,
        provenance=coco_provenance(result, coco, _coco_command(args)),
        intervals=result.intervals,
        detection_intervals=result.detection_intervals,
        range_intervals=result.range_intervals,
        header=header,
    )
    _write_estimate(out, name, text, prefix)
    recall = (
        ""
        if result.novelty_recall is None
        else (f", tau = {result.offset:.6g} (ood recall {result.novelty_recall:.4f})")
    )
    counts = np.asarray(result.counts).sum(axis=1)
    print(
        f"wrote {out}: {len(model.labels)}-label model {name!r} from {detected} detections "
        f"(id {counts[0]}, ood {counts[1]}, bg {counts[2]}){missed}{recall}; "
        f"{coco.below_floor} detections below the score floor, {coco.ignored_detections} on "
        "ignore regions"
    )
    return 0


def _coco_command(args: argparse.Namespace) -> str:
    """The from-coco command line with every option that shaped the model, defaults too."""
    words = ["navsim", "perception", "from-coco", "--gt", args.gt, "--detections"]
    words += [args.detections, "--known", ",".join(args.known), "--unknown"]
    words += [",".join(args.unknown)]
    if args.ignore:
        words += ["--ignore", ",".join(args.ignore)]
    words += ["--iou", repr(args.iou), "--score-floor", repr(args.score_floor)]
    if args.novelty_recall is not None:
        words += ["--novelty-recall", repr(args.novelty_recall), "--score-fields"]
        words += list(args.score_fields)
    elif args.threshold is not None:
        words += ["--threshold", repr(args.threshold), "--objectness-field"]
        words += [args.objectness_field]
    for option, value in (
        ("--unknown-category", args.unknown_category),
        ("--background-category", args.background_category),
    ):
        if value is not None:
            words += [option, value]
    words += ["--bootstrap", str(args.bootstrap), "--seed", str(args.seed)]
    words += ["--sample", args.sample]
    if args.prior is not None:
        words += ["--prior", repr(args.prior)]
    if args.range_field is not None:
        words += ["--range-field", args.range_field, "--range-bins"]
        words += [",".join(f"{e:g}" for e in args.range_bins)]
    if args.description:
        words += ["--description", args.description]
    if args.name:
        words += ["--name", args.name]
    words += ["--out", args.out]
    return shlex.join(words)


def _checked_out(text: str, name: str, force: bool, prefix: str) -> None:
    """Refuse an --out / --name pair that would not make a loadable, new model file."""
    out = Path(text)
    if out.suffix != ".toml":
        raise UsageError(f"{prefix}: --out: {text!r}, expected a path ending in .toml")
    if not NAME_PATTERN.fullmatch(name):
        raise UsageError(f"{prefix}: --name: {name!r}, expected letters, digits, '.', '_' or '-'")
    if name != out.stem:
        raise UsageError(
            f"{prefix}: --name: {name!r} differs from the stem of --out ({out.stem!r}), "
            "expected them equal"
        )
    if out.exists() and not force:
        raise UsageError(f"{prefix}: --out: {text} exists, expected a new file (or --force)")
    check_output(check_output_file, f"{prefix}: --out", out, (".toml",))


def _collapse(args: argparse.Namespace) -> int:
    import hashlib

    from navsim.perception.collapse import collapse, provenance_table

    out = Path(args.out)
    name = args.name or out.stem
    prefix = "navsim perception collapse"
    _checked_out(args.out, name, args.force, prefix)
    source = _read(args.model)
    digest = None if source.path is None else hashlib.sha256(source.path.read_bytes()).hexdigest()
    try:
        model = collapse(
            source.model,
            name=name,
            object_clearance=args.object_clearance,
            description=args.description,
            source_sha256=digest,
        )
    except ValueError as exc:
        raise UsageError(f"{prefix}: {args.model}: {exc}") from None
    header = [
        f"Derived by `navsim perception collapse {source.model.name}`: the two-class detector",
        f"{source.model.name} would be without its background/unknown split (object = id + ood,",
        "none = bg). Regenerate it with that command rather than editing it; source_sha256 is",
        "the hash of the source file.",
    ]
    header += [f"Source: {note}." for note in source.notes]
    text = format_model_file(
        model,
        provenance=provenance_table(source.model, args.object_clearance, digest),
        header=header,
    )
    try:
        write_model_file(out, text)
    except ModelFileError as exc:
        raise UsageError(str(exc)) from None
    rows = ", ".join(f"{c} {p:.3f}" for c, p in zip(TRUE_CLASSES, model.matrix[:, 0], strict=True))
    clearance = model.clearance_m[0]
    print(
        f"wrote {out}: {name!r}, P(object | true class): {rows}; object clearance {clearance:g} m"
    )
    return 0
