"""``navsim schema model|scenario``: print (or write) the JSON Schema of a model or scenario file.

``--out FILE`` is checked before anything is written and written atomically (a temporary file
in the same folder, renamed over it): a refused or interrupted command leaves nothing behind.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from navsim.cli.argtypes import check_output

KINDS = ("model", "scenario")


def add_parser(subparsers) -> None:
    """Register ``schema`` on the top-level subparsers."""
    parser = subparsers.add_parser(
        "schema",
        help="print the JSON Schema of a perception-model or scenario file",
        description=(
            "Print the JSON Schema (draft 7) that navsim checks every perception-model file "
            "(model) or scenario file (scenario) against, before the rules that relate numbers "
            "to each other (rows summing to 1, start and goal inside the volume). An editor "
            "with Taplo (VS Code's Even Better TOML) completes and checks a file whose first "
            "line names the schema: '#:schema ./model.schema.json' after 'navsim schema model "
            "--out model.schema.json'. The shipped models and scenarios name the copies installed "
            "with navsim, and the files navsim perception from-detections, from-coco and "
            "collapse write name them too."
        ),
    )
    parser.add_argument("kind", choices=KINDS, help="which file's schema")
    parser.add_argument(
        "--out",
        metavar="FILE.json",
        help="write the schema to FILE.json (replacing it) instead of printing it",
    )
    parser.set_defaults(handler=_schema)


def schema_text(kind: str) -> str:
    """The schema of ``kind`` as the shipped ``.schema.json`` files hold it."""
    if kind == "model":
        from navsim.perception.files import model_schema

        node = model_schema()
    else:
        from navsim.study.scenario import scenario_schema

        node = scenario_schema()
    return json.dumps(node, indent=2) + "\n"


def _schema(args: argparse.Namespace) -> int:
    from navsim.cli.outputs import check_output_file
    from navsim.perception.files import write_atomically

    text = schema_text(args.kind)
    if args.out is None:
        print(text, end="")
        return 0
    out = Path(check_output(check_output_file, "navsim schema: --out", args.out, (".json",)))
    write_atomically(out, text)
    print(f"wrote {out}: the JSON Schema of a {args.kind} file")
    return 0
