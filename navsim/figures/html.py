"""OUT/report.html: a sweep as one self-contained page, to share as a single file.

The page is laid out for reading in a laptop window: a table of contents (links to the
sections' anchors), then every sweep figure inlined as a base64 PNG (no file, font or script is
fetched), the summary table with its 95% intervals, why missions ended and were unsafe, the
paired comparisons of every agent against the baseline and the ``compare_to`` agents
(``navsim.study.compare``), one collapsed ``<details>`` per family, the episodes that failed, if
any, and last the store's manifest (command, times, package versions) and the scenario's full
text. Every table sits in its own box (``div.table-box``) that scrolls sideways where the table
is wider than the window, so the page itself never is; headers wrap.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from navsim.figures.sweep import PLANE_RANGE, PNG_DPI, data_figures
from navsim.study.compare import FAMILY_ALPHA, families, format_p, sweep_data_comparisons
from navsim.study.results import SweepData, read_sweep

REPORT_NAME = "report.html"

CAPTIONS = {
    "safety_efficiency": (
        "Safety/efficiency plane over N = {n}: unsafe rate (collision or true-zone "
        "intrusion) against completion rate, one marker per agent and N, marker area growing "
        "with N, 95% Wilson intervals both ways; the ideal corner is bottom right."
    ),
    "safe_mission": (
        "Safe-mission rate (completed and never unsafe) against N, 95% Wilson bands; the "
        "oracle (dashed) is the upper bound. Shaded densities: no world's ground truth admits "
        "a path, so no agent can complete a safe mission there."
    ),
    "unsafe_causes": (
        "Why missions were unsafe: per agent and N the unsafe rate, split by the cause of the "
        "collision where there was one, else of the first intrusion into a true zone (what the "
        "agent believed about the object at that moment)."
    ),
    "metrics": (
        "Completion rate and unsafe rate against N (95% Wilson bands), the median "
        "completion time of completed episodes (95% bootstrap intervals), SPL (success "
        "weighted by path length) and SCT (success weighted by completion time: completed x "
        "T* / max(T, T*), T* the fastest completion along the ground-truth path)."
    ),
    "variants": (
        "Safe-mission rate against N in each [sweep.vary] variant, base first (95% Wilson "
        "bands); every other figure and table of this page is the base scenario's."
    ),
}

FIGURE_TITLES = {
    "safety_efficiency": "Safety/efficiency plane",
    "safe_mission": "Safe missions",
    "metrics": "Completion, unsafe rate, time, SPL, SCT",
    "unsafe_causes": "Why missions were unsafe",
    "variants": "Safe missions in each variant",
}
"""Table-of-contents entry of each figure (its key where it has none)."""

SECTION_IDS = {
    "figures": "Figures",
    "summary": "Summary",
    "causes": "Why missions ended",
    "comparisons": "Paired comparisons",
    "failed": "Failed episodes",
    "run": "Run",
    "scenario": "Scenario",
}
"""Anchor and table-of-contents entry of each section, in page order."""

TABLE_BOX = "table-box"
"""Class of the box around every table: it scrolls sideways, so the page never does."""

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2em auto; max-width: 1320px; color: #222;
       padding: 0 1em; line-height: 1.35; }
h1 { font-size: 1.5em; margin: 0 0 0.3em; } h2 { font-size: 1.2em; margin-top: 1.6em; }
nav.toc { font-size: 0.9em; border-top: 1px solid #ddd; border-bottom: 1px solid #ddd;
          padding: 0.3em 0; margin: 0.6em 0 1em; }
nav.toc ul { list-style: none; margin: 0; padding: 0; display: flex; flex-wrap: wrap;
             gap: 0.2em 1.2em; }
nav.toc > ul > li:first-child { flex-basis: 100%; }
nav.toc ul ul { display: inline-flex; gap: 0 0.5em; margin-left: 0.3em; }
nav.toc ul ul li + li::before { content: "\\00b7"; margin-right: 0.5em; color: #888; }
p.warning { color: #a00; font-weight: 600; }
div.table-box { max-width: 100%; overflow-x: auto; margin: 0.4em 0 1em; }
table { border-collapse: collapse; font-size: 0.82em; }
th, td { border: 1px solid #ccc; padding: 3px 5px; text-align: right; }
th { background: #f2f2f2; vertical-align: bottom; overflow-wrap: break-word; }
th[colspan] { text-align: center; vertical-align: middle; }
td { white-space: nowrap; } tbody tr:nth-child(even) { background: #fafafa; }
td.agent, th.agent { text-align: left; }
td.agent { white-space: normal; min-width: 9em; }
details { margin: 0.3em 0; } details > summary { cursor: pointer; padding: 0.2em 0; }
details[open] > summary { font-weight: 600; }
figure { margin: 1.2em 0; } figcaption { font-size: 0.85em; color: #555; max-width: 900px; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; max-width: 100%; }
dl { display: grid; grid-template-columns: max-content minmax(0, 1fr); gap: 2px 12px;
     font-size: 0.85em; }
dt { font-weight: 600; } dd { margin: 0; overflow-wrap: anywhere; }
code { overflow-wrap: anywhere; }
"""


def figure_png_base64(fig: Figure) -> str:
    """The figure as a base64-encoded PNG (150 dpi)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=PNG_DPI)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _number(value: object, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "&ndash;"
    return f"{value:.{digits}f}"


def _interval(row: pd.Series, name: str, value_column: str, digits: int = 2) -> str:
    value = row[value_column]
    if isinstance(value, float) and math.isnan(value):
        return "&ndash;"
    lo, hi = row[f"{name}_lo"], row[f"{name}_hi"]
    if isinstance(lo, float) and math.isnan(lo):
        return _number(value, digits)
    return f"{value:.{digits}f} <small>[{lo:.{digits}f}, {hi:.{digits}f}]</small>"


def table_box_html(head: str, rows: Sequence[str]) -> str:
    """A table (``head``: its header row, ``rows``: its body rows) in its own scrolling box.

    The box (``div.table-box``) is as wide as the page at most and scrolls sideways where the
    table is wider still, so that no table widens the page itself.
    """
    body = "\n".join(rows)
    return (
        f'<div class="{TABLE_BOX}"><table>\n<thead>{head}</thead>\n<tbody>\n{body}\n'
        "</tbody></table></div>"
    )


def summary_table_html(summary: pd.DataFrame) -> str:
    """The summary as an HTML table: rates and median time with their 95% intervals."""
    if summary.empty:
        return "<p>No finished episodes yet.</p>"
    head = (
        '<tr><th class="agent">agent</th><th>N</th><th>episodes</th><th>completion</th>'
        "<th>unsafe</th><th>collision</th><th>safe mission</th><th>median time (s)</th>"
        "<th>relative time</th><th>SPL</th><th>SCT</th></tr>"
    )
    rows = []
    for _, row in summary.iterrows():
        cells = [
            f'<td class="agent">{html.escape(str(row["agent"]))}</td>',
            f"<td>{int(row['n_objects'])}</td>",
            f"<td>{int(row['episodes'])}</td>",
            *(
                f"<td>{_interval(row, name, f'{name}_rate')}</td>"
                for name in ("completion", "unsafe", "collision", "safe_mission")
            ),
            f"<td>{_interval(row, 'median_time', 'median_time_s', 1)}</td>",
            f"<td>{_number(row.get('relative_time'))}</td>",
            f"<td>{_number(row.get('spl'))}</td>",
            f"<td>{_number(row.get('sct'))}</td>",
        ]
        rows.append(f"<tr>{''.join(cells)}</tr>")
    return table_box_html(head, rows)


def causes_table_html(summary: pd.DataFrame) -> str:
    """Why missions ended and why they were unsafe: feasibility, stuck / timeout, causes.

    The causes' columns are grouped under a spanning header per kind (collision, intrusion),
    each column headed by the rest of its legend text, so that the table fits a laptop window.
    """
    from navsim.figures.sweep import UNSAFE_CAUSE_STYLE
    from navsim.study.report import UNSAFE_CAUSES

    if summary.empty:
        return ""
    split = [UNSAFE_CAUSE_STYLE[c][0].partition(": ") for c in UNSAFE_CAUSES]
    groups = [
        (kind, [rest or kind for _, _, rest in labels])
        for kind, labels in itertools.groupby(split, key=lambda parts: parts[0])
    ]
    single = "".join(
        f'<th rowspan="2">{h}</th>'
        for h in ("N", "feasible worlds", "stuck", "timeout", "safe mission (feasible)", "unsafe")
    )
    head = (
        f'<tr><th class="agent" rowspan="2">agent</th>{single}'
        + "".join(f'<th colspan="{len(sub)}">{html.escape(kind)}</th>' for kind, sub in groups)
        + '<th rowspan="2">way-out share of flight</th></tr>\n<tr>'
        + "".join(f"<th>{html.escape(text)}</th>" for _, sub in groups for text in sub)
        + "</tr>"
    )
    rows = []
    for _, row in summary.iterrows():
        cells = [
            f'<td class="agent">{html.escape(str(row["agent"]))}</td>',
            f"<td>{int(row['n_objects'])}</td>",
            f"<td>{int(row['feasible_worlds'])}/{int(row['episodes'])}</td>",
            f"<td>{_interval(row, 'stuck', 'stuck_rate')}</td>",
            f"<td>{_interval(row, 'timeout', 'timeout_rate')}</td>",
            f"<td>{_interval(row, 'safe_mission_feasible', 'safe_mission_feasible_rate')}</td>",
            f"<td>{_number(row['unsafe_rate'])}</td>",
            *(f"<td>{_number(row[f'unsafe_{c}_rate'])}</td>" for c in UNSAFE_CAUSES),
            f"<td>{_number(row['escape_share'])}</td>",
        ]
        rows.append(f"<tr>{''.join(cells)}</tr>")
    return table_box_html(head, rows)


def comparisons_html(table: pd.DataFrame) -> str:
    """The paired comparisons (``navsim.study.compare.sweep_comparisons``), one table per family.

    Each family's table is collapsed in its own ``<details>``, whose ``<summary>`` names the
    metric and family and counts the rows and those below ``FAMILY_ALPHA`` after Holm.
    """
    if table.empty:
        return "<p>No reference agent (baseline or compare_to) to compare against.</p>"
    blocks = []
    for family, part in families(table):
        metric = part["metric"].iloc[0]
        time = metric == "time"
        if time:
            what = (
                "median over the seeds both completed of B's completion time / A's, 95% "
                "percentile-bootstrap interval; p: exact sign test"
            )
            head = ["B/A [95% CI]", "A median s", "B median s", "A slower", "B slower"]
        else:
            what = (
                "B - A over the seeds both flew, 95% interval by Newcombe's hybrid score method "
                "for paired proportions; p: exact McNemar test"
            )
            head = ["A", "B", "B - A [95% CI]", "A only", "B only"]
        cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
        header = (
            f'<tr><th class="agent">agent A</th><th class="agent">agent B</th><th>N</th>'
            f"<th>pairs</th>{cells}"
            "<th>p</th><th>p (Holm)</th></tr>"
        )
        rows = []
        for _, row in part.iterrows():
            if time:
                values = [
                    f"{_number(row['ratio'])} <small>[{_number(row['ratio_lo'])}, "
                    f"{_number(row['ratio_hi'])}]</small>",
                    _number(row["a_median_s"], 1),
                    _number(row["b_median_s"], 1),
                ]
            else:
                values = [
                    _number(row["a_rate"]),
                    _number(row["b_rate"]),
                    f"{row['diff']:+.2f} <small>[{row['diff_lo']:+.2f}, "
                    f"{row['diff_hi']:+.2f}]</small>",
                ]
            values += [str(int(row["discordant_ab"])), str(int(row["discordant_ba"]))]
            strong = row["p_holm"] < FAMILY_ALPHA
            holm_text = format_p(row["p_holm"])
            values += [format_p(row["p_value"]), f"<b>{holm_text}</b>" if strong else holm_text]
            rows.append(
                f'<tr><td class="agent">{html.escape(str(row["agent_a"]))}</td>'
                f'<td class="agent">{html.escape(str(row["agent_b"]))}</td>'
                f"<td>{int(row['n_objects'])}</td><td>{int(row['n_pairs'])}</td>"
                + "".join(f"<td>{v}</td>" for v in values)
                + "</tr>"
            )
        title = f"{metric}: {family}"
        strong_rows = int((part["p_holm"] < FAMILY_ALPHA).sum())
        blocks.append(
            f'<details id="comparison-{len(blocks) + 1}"><summary>{html.escape(title)} '
            f"<small>({len(part)} rows, {strong_rows} below {FAMILY_ALPHA} after Holm)</small>"
            f"</summary>\n<p><small>{html.escape(what)}; Holm over the {len(part)} rows of this "
            f"table (bold: below {FAMILY_ALPHA}).</small></p>\n"
            + table_box_html(header, rows)
            + "\n</details>"
        )
    return "\n".join(blocks)


def _manifest_html(manifest: dict[str, str], episodes: pd.DataFrame) -> str:
    items = []
    for key in (
        "scenario_name",
        "scenario_hash",
        "command",
        "created_at",
        "started_at",
        "finished_at",
    ):
        if manifest.get(key):
            items.append((key.replace("_", " "), manifest[key]))
    errors = int((episodes["status"] != "ok").sum()) if len(episodes) else 0
    items.append(("episodes", f"{len(episodes) - errors} finished, {errors} failed"))
    try:
        versions = json.loads(manifest.get("versions", "{}"))
        items.append(("versions", ", ".join(f"{k} {v}" for k, v in versions.items())))
    except json.JSONDecodeError:
        pass
    body = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(str(v))}</dd>" for k, v in items)
    return f"<dl>{body}</dl>"


def _errors_html(episodes: pd.DataFrame) -> str:
    if episodes.empty:
        return ""
    failed = episodes[episodes["status"] != "ok"]
    if failed.empty:
        return ""
    items = []
    for _, row in failed.iterrows():
        lines = str(row.get("error") or "").strip().splitlines()
        last = lines[-1] if lines else "unknown error"
        items.append(
            f"<li>{html.escape(str(row['agent']))} N={int(row['n_objects'])} "
            f"seed={int(row['seed'])}: <code>{html.escape(last)}</code></li>"
        )
    return _section("failed", f"Failed episodes ({len(failed)})", f"<ul>{''.join(items)}</ul>")


def build_html_report(
    out_folder: str | Path,
    *,
    agents: Sequence[str] | None = None,
    objects_range: tuple[int, int] = PLANE_RANGE,
    data: SweepData | None = None,
    comparisons: pd.DataFrame | None = None,
) -> str:
    """The report page of a sweep folder as one HTML string (figures drawn in memory).

    ``data`` (the folder's ``read_sweep``) and ``comparisons`` (its ``sweep_data_comparisons``)
    are read or computed here unless the caller has them already.

    Raises:
        FileNotFoundError: where the folder holds no results store.
        ValueError: for an agent the results do not hold.
    """
    data = read_sweep(out_folder) if data is None else data
    manifest = data.manifest
    text = manifest.get("scenario_text", "")
    name = manifest.get("scenario_name") or Path(out_folder).name
    try:
        description = str(tomllib.loads(text).get("description", ""))
    except tomllib.TOMLDecodeError:
        description = ""
    summary = data.summary
    if agents is not None and not summary.empty:
        summary = summary[summary["agent"].isin(agents)]
    figures = data_figures(data, agents=agents, objects_range=objects_range)
    if comparisons is None:
        comparisons = sweep_data_comparisons(data)
    if agents is not None and not comparisons.empty:
        comparisons = comparisons[comparisons["agent_b"].isin(agents)]
    blocks = []
    for key, fig in figures.items():
        caption = CAPTIONS.get(key, "").format(n=_plane_n_text(summary, objects_range))
        blocks.append(
            f'<figure id="{key}"><img alt="{html.escape(key)}" '
            f'src="data:image/png;base64,{figure_png_base64(fig)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    errors = _errors_html(data.episodes)
    comparisons_intro = (
        ""
        if comparisons.empty
        else "<p><small>One table per family, collapsed: open one to read it.</small></p>\n"
    )
    failed = int((data.episodes["status"] != "ok").sum()) if len(data.episodes) else 0
    title = f"navsim sweep: {name}"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>{html.escape(description)}</p>" if description else "",
        (
            f'<p class="warning">{failed} episode{"s" if failed != 1 else ""} failed: see '
            '<a href="#failed">Failed episodes</a>.</p>'
        )
        if failed
        else "",
        _toc_html(list(figures), failed=bool(errors)),
        f'<section id="figures" aria-label="{SECTION_IDS["figures"]}">',
        *blocks,
        "</section>",
        _section("summary", "Summary (95% intervals over seeds)", summary_table_html(summary)),
        _section(
            "causes", "Why missions ended and why they were unsafe", causes_table_html(summary)
        ),
        _section(
            "comparisons",
            "Paired comparisons (every agent at a seed flies the same world)",
            comparisons_intro + comparisons_html(comparisons),
        ),
        errors,
        _section("run", "Run", _manifest_html(manifest, data.episodes)),
        _section("scenario", "Scenario", f"<pre>{html.escape(text)}</pre>"),
        "</body></html>",
    ]
    return "\n".join(p for p in parts if p) + "\n"


def _plane_n_text(summary: pd.DataFrame, objects_range: tuple[int, int]) -> str:
    """The N the safety/efficiency plane shows: those of the summary within the range."""
    lo, hi = objects_range
    if summary.empty:
        return f"{lo}..{hi}"
    values = sorted({int(n) for n in summary["n_objects"] if lo <= n <= hi})
    if not values:
        return f"{lo}..{hi} (none in this sweep)"
    return ", ".join(str(n) for n in values)


def _section(anchor: str, heading: str, body: str) -> str:
    """A ``<section>`` with the id ``anchor`` (the table of contents links to it)."""
    return f'<section id="{anchor}">\n<h2>{html.escape(heading)}</h2>\n{body}\n</section>'


def _toc_html(figure_keys: Sequence[str], *, failed: bool) -> str:
    """The table of contents: a link to every section's anchor and to every figure's."""
    items = []
    for anchor, text in SECTION_IDS.items():
        if anchor == "failed" and not failed:
            continue
        link = f'<a href="#{anchor}">{html.escape(text)}</a>'
        if anchor == "figures" and figure_keys:
            sub = "".join(
                f'<li><a href="#{key}">{html.escape(FIGURE_TITLES.get(key, key))}</a></li>'
                for key in figure_keys
            )
            link += f":<ul>{sub}</ul>"
        items.append(f"<li>{link}</li>")
    return f'<nav class="toc" aria-label="contents"><ul>{"".join(items)}</ul></nav>'


def write_html_report(
    out_folder: str | Path,
    *,
    agents: Sequence[str] | None = None,
    objects_range: tuple[int, int] = PLANE_RANGE,
    folder: str | Path | None = None,
    data: SweepData | None = None,
    comparisons: pd.DataFrame | None = None,
) -> Path:
    """Write the report page (see ``build_html_report``) and return its path.

    Args:
        out_folder: the sweep folder whose store is read.
        agents: agents to show (default: all).
        objects_range: inclusive N range of the safety/efficiency plane.
        folder: where ``report.html`` goes (default: ``out_folder``, the sweep's own report; a
            report of a subset belongs next to that subset's figures instead).
        data: the folder's ``read_sweep``, where the caller has read it already.
        comparisons: its ``sweep_data_comparisons``, likewise.
    """
    page = build_html_report(out_folder, agents=agents, objects_range=objects_range, data=data,
                             comparisons=comparisons)  # fmt: skip
    path = Path(out_folder if folder is None else folder) / REPORT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{REPORT_NAME}.tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path
