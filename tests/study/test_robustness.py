"""``navsim robustness``: the per-variant table recomputed with scipy, verdicts, figure, CLI."""

import inspect
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SMALL
from scipy import stats

import navsim.study.scenario
from navsim.cli.main import main
from navsim.figures.robustness import plot_robustness, write_robustness_figure
from navsim.study.compare import compare, newcombe_paired
from navsim.study.results import read_sweep
from navsim.study.robustness import (
    COLUMNS,
    JSON_KEYS,
    agent_rates,
    format_robustness,
    json_rows,
    rank_agreement,
    robustness,
    variants_of,
    verdicts,
)
from navsim.study.store import ResultStore

ISSUE_KEYS = ("variant", "n_objects", "agent_a", "agent_b", "metric", "n_pairs", "a_rate",
              "b_rate", "diff", "diff_ci95", "p_value", "p_holm", "kendall_tau")  # fmt: skip
AGENTS = ("oracle", "A", "B", "C")
VARIANTS = ("base", "perception.range_m=20", "planner.cell_m=1.0")


def run_cli(*argv: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def episode(variant, agent, n, seed, *, safe, status="ok") -> dict:
    return {"variant": variant, "agent": agent, "n_objects": n, "seed": seed, "status": status,
            "safe_mission": safe, "completed": safe, "unsafe": not safe, "collided": False,
            "time_s": 30.0}  # fmt: skip


def synthetic(seed: int = 7, seeds: int = 25) -> pd.DataFrame:
    """Three variants x N 15, 30 x four agents, random outcomes, some failed and missing rows."""
    rng = np.random.default_rng(seed)
    base_rate = {"oracle": 0.95, "A": 0.75, "B": 0.5, "C": 0.6}
    rows = []
    for k, variant in enumerate((VARIANTS[1], VARIANTS[0], VARIANTS[2])):  # base not first
        for n in (15, 30):
            for s in range(seeds):
                for agent, p in base_rate.items():
                    if variant == "planner.cell_m=1.0" and agent == "B" and s % 7 == 3:
                        continue  # B missed some seeds here: those do not pair
                    status = "error" if (s + k) % 11 == 5 and agent == "A" else "ok"
                    q = p - 0.002 * n + 0.1 * k * (agent == "C")
                    rows.append(episode(variant, agent, n, s, safe=bool(rng.random() < q),
                                        status=status))  # fmt: skip
    return pd.DataFrame(rows)


def holm_by_hand(p: list[float]) -> list[float]:
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    adjusted, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adjusted[i] = min(1.0, running)
    return adjusted


def expected_table(episodes: pd.DataFrame, a: str, b: str, metric: str) -> list[dict]:
    """The robustness rows recomputed from the episodes here, with scipy, without navsim."""
    ok = episodes[episodes["status"] == "ok"]
    variants = ["base"] + [v for v in dict.fromkeys(episodes["variant"]) if v != "base"]
    rows = []
    for variant in variants:
        here = ok[ok["variant"] == variant]
        for n in sorted(set(here["n_objects"])):
            at = here[here["n_objects"] == n]
            x = at[at["agent"] == a].set_index("seed")[metric].astype(bool)
            y = at[at["agent"] == b].set_index("seed")[metric].astype(bool)
            seeds = sorted(set(x.index) & set(y.index))
            if not seeds:
                continue
            x, y = x.loc[seeds].to_numpy(), y.loc[seeds].to_numpy()
            a_only, b_only = int(np.sum(x & ~y)), int(np.sum(~x & y))
            both, neither = int(np.sum(x & y)), int(np.sum(~x & ~y))
            p = 1.0 if a_only + b_only == 0 else stats.binomtest(a_only, a_only + b_only).pvalue
            rates = at.groupby("agent")[metric].mean()
            base_at = ok[(ok["variant"] == "base") & (ok["n_objects"] == n)]
            base_rates = base_at.groupby("agent")[metric].mean()
            shared = sorted(set(rates.index) & set(base_rates.index))
            tau = math.nan
            if variant != "base" and len(shared) >= 2:
                tau = stats.kendalltau(rates[shared], base_rates[shared]).statistic
            rows.append({"variant": variant, "n_objects": n, "n_pairs": len(seeds),
                         "a_rate": x.mean(), "b_rate": y.mean(), "diff": y.mean() - x.mean(),
                         "ci": newcombe_paired(both, b_only, a_only, neither),
                         "discordant_ab": a_only, "discordant_ba": b_only, "p_value": p,
                         "kendall_tau": tau,
                         "tau_agents": len(shared) if variant != "base" else 0})  # fmt: skip
    for row, adjusted in zip(rows, holm_by_hand([r["p_value"] for r in rows])):
        row["p_holm"] = adjusted
    return rows


@pytest.mark.parametrize("metric", ["safe_mission", "unsafe", "completed"])
def test_table_recomputed_with_scipy(metric):
    episodes = synthetic()
    table = robustness(episodes, "A", "B", metric=metric)
    assert tuple(table.columns) == COLUMNS
    expected = expected_table(episodes, "A", "B", metric)
    assert len(table) == len(expected) == len(VARIANTS) * 2
    for got, want in zip(table.to_dict("records"), expected):
        assert (got["variant"], got["n_objects"]) == (want["variant"], want["n_objects"])
        assert (got["agent_a"], got["agent_b"], got["metric"]) == ("A", "B", metric)
        for key in ("n_pairs", "discordant_ab", "discordant_ba", "tau_agents"):
            assert got[key] == want[key], key
        for key in ("a_rate", "b_rate", "diff", "p_value", "p_holm"):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-15), key
        assert (got["diff_lo"], got["diff_hi"]) == pytest.approx(want["ci"], rel=1e-12)
        assert got["diff_lo"] <= got["diff"] <= got["diff_hi"]
        assert got["p_value"] <= got["p_holm"] <= 1.0
        if math.isnan(want["kendall_tau"]):
            assert math.isnan(got["kendall_tau"])
        else:
            assert got["kendall_tau"] == pytest.approx(want["kendall_tau"], rel=1e-12)
    assert list(dict.fromkeys(table["variant"])) == list(VARIANTS)
    assert table["kendall_tau"][table["variant"] == "base"].isna().all()
    assert table["kendall_tau"][table["variant"] != "base"].notna().all()
    # B missed seeds in one variant; A's failed episodes never pair
    cell = table[table["variant"] == "planner.cell_m=1.0"]
    assert (cell["n_pairs"] < 25).all()


def test_each_variant_row_is_compare_within_the_variant():
    episodes = synthetic(seed=11)
    table = robustness(episodes, "oracle", "C", objects=[30])
    assert set(table["n_objects"]) == {30}
    for variant in VARIANTS:
        ours = table[table["variant"] == variant].iloc[0]
        theirs = compare(episodes[episodes["variant"] == variant], [("oracle", "C")],
                         objects=[30]).iloc[0]  # fmt: skip
        for key in ("n_pairs", "a_rate", "b_rate", "diff", "diff_lo", "diff_hi", "p_value"):
            assert ours[key] == theirs[key], key


def test_a_frame_without_variants_is_one_base_variant():
    episodes = synthetic().query("variant == 'base'").drop(columns="variant")
    assert variants_of(episodes) == ["base"]
    table = robustness(episodes, "A", "B")
    assert list(table["variant"]) == ["base", "base"]
    assert table["kendall_tau"].isna().all() and (table["tau_agents"] == 0).all()
    plain = compare(episodes, [("A", "B")])
    for key in ("n_objects", "n_pairs", "diff", "diff_lo", "diff_hi", "p_value", "p_holm"):
        assert table[key].tolist() == plain[key].tolist(), key
    # the same frame with a variant column of "base" gives the same table
    again = robustness(episodes.assign(variant="base"), "A", "B")
    pd.testing.assert_frame_equal(table, again)


def test_variant_order_is_base_first_then_first_appearance():
    rows = [episode(v, agent, 15, 0, safe=True) for v in ("z=1", "base", "a=2", "z=1")
            for agent in ("A", "B")]  # fmt: skip
    assert variants_of(pd.DataFrame(rows)) == ["base", "z=1", "a=2"]
    assert variants_of(pd.DataFrame(rows[:2])) == ["z=1"]  # no base: no tau, still a table
    assert variants_of(pd.DataFrame(columns=["agent", "variant"])) == []
    table = robustness(pd.DataFrame(rows[:2]), "A", "B")
    assert list(table["variant"]) == ["z=1"] and math.isnan(table["kendall_tau"].iloc[0])


def test_rank_agreement_ties_and_undefined_cases():
    # tau-b with a tie on one side, against scipy's value computed by hand:
    # pairs (x1,x2) tied in x; (1,3), (2,3) concordant; n0 = 3, n1 = 1 (ties in x), n2 = 0
    rates = pd.Series({"a": 0.5, "b": 0.5, "c": 1.0})
    base = pd.Series({"a": 0.2, "b": 0.3, "c": 0.9, "d": 0.1})  # d flew only the base
    tau, k = rank_agreement(rates, base)
    assert k == 3 and tau == pytest.approx(2 / math.sqrt((3 - 1) * 3), rel=1e-12)
    assert tau == pytest.approx(stats.kendalltau([0.5, 0.5, 1], [0.2, 0.3, 0.9]).statistic)
    assert rank_agreement(pd.Series({"a": 1.0, "b": 0.0}), pd.Series({"a": 0.0, "b": 1.0})) == (
        -1.0,
        2,
    )
    tau, k = rank_agreement(pd.Series({"a": 0.5, "b": 0.5}), pd.Series({"a": 0.1, "b": 0.2}))
    assert math.isnan(tau) and k == 2  # no order on one side
    tau, k = rank_agreement(pd.Series({"a": 0.5}), base)
    assert math.isnan(tau) and k == 1


def test_agent_rates_count_status_ok_episodes_only():
    rows = [episode("base", "A", 15, s, safe=s < 2, status="ok" if s < 3 else "error")
            for s in range(5)]  # fmt: skip
    rates = agent_rates(pd.DataFrame(rows), "safe_mission")
    assert rates.loc[("base", 15, "A")] == pytest.approx(2 / 3)


def verdict_frame(metric_event: dict[str, list[tuple[int, int]]]) -> pd.DataFrame:
    """Per variant, (A's events, B's events) among 20 seeds at N = 30 with no shared event."""
    rows = []
    for variant, (a_events, b_events) in metric_event.items():
        for s in range(20):
            rows.append(episode(variant, "A", 30, s, safe=s < a_events))
            rows.append(episode(variant, "B", 30, s, safe=20 - s <= b_events))
    return pd.DataFrame(rows)


def test_verdicts_count_variants_after_holm_in_the_metric_direction():
    # A safe on 18 seeds, B on 2, none shared: 16 vs 0 discordant, p ~ 3e-5 each
    strong_a, strong_b, tie = (18, 2), (2, 18), (10, 10)
    frame = verdict_frame({"base": strong_a, "v=1": strong_a, "v=2": tie, "v=3": strong_a})
    table = robustness(frame, "A", "B")
    assert verdicts(table) == [
        "N=30: A safer than B in 3 of 4 variants after Holm (alpha 0.05), never the reverse"
    ]
    # unsafe = not safe here: lower is better, so the same seeds make A less often unsafe
    assert verdicts(robustness(frame, "A", "B", metric="unsafe")) == [
        "N=30: A less often unsafe than B in 3 of 4 variants after Holm (alpha 0.05), "
        "never the reverse"
    ]
    frame = verdict_frame({"base": strong_b, "v=1": strong_a, "v=2": strong_b, "v=3": tie})
    assert verdicts(robustness(frame, "A", "B")) == [
        "N=30: B safer than A in 2 of 4 variants after Holm (alpha 0.05), the reverse in 1"
    ]
    frame = verdict_frame({"base": tie, "v=1": tie})
    lines = verdicts(robustness(frame, "A", "B", metric="completed"))
    assert lines == [
        "N=30: no significant difference in completed between A and B in any of 2 variants "
        "after Holm (alpha 0.05)"
    ]
    # a row that is significant before Holm but not after does not count
    frame = verdict_frame({"base": (7, 0), **{f"v={k}": tie for k in range(4)}})
    table = robustness(frame, "A", "B")
    assert table["p_value"].iloc[0] < 0.05 < table["p_holm"].iloc[0]
    assert "no significant difference" in verdicts(table)[0]
    assert verdicts(table.iloc[:0]) == []


def test_verdicts_one_line_per_n_in_order():
    table = robustness(synthetic(), "oracle", "B")
    lines = verdicts(table)
    assert [line.split(":")[0] for line in lines] == ["N=15", "N=30"]
    assert all("of 3 variants after Holm (alpha 0.05)" in line for line in lines)


def test_bad_arguments():
    with pytest.raises(ValueError, match="metric"):
        robustness(synthetic(), "A", "B", metric="time")
    with pytest.raises(ValueError, match="differ"):
        robustness(synthetic(), "A", "A")
    assert robustness(synthetic(), "A", "nobody").empty


def test_json_rows_keys_and_text_table():
    table = robustness(synthetic(), "A", "B")
    rows = json_rows(table)
    json.dumps(rows)  # plain types only
    for row, record in zip(rows, table.to_dict("records")):
        assert tuple(row)[: len(ISSUE_KEYS)] == ISSUE_KEYS == JSON_KEYS
        assert row["diff_ci95"] == [record["diff_lo"], record["diff_hi"]]
    assert rows[0]["kendall_tau"] is None and rows[-1]["kendall_tau"] is not None
    text = format_robustness(table)
    assert text.splitlines()[0].startswith("safe_mission (higher is better)")
    assert len(text.splitlines()) == 3 + len(table)


def test_forest_plot_draws_the_table(tmp_path):
    table = robustness(synthetic(), "A", "B")
    fig = plot_robustness(table)
    axes = fig.axes
    lo, hi = table["n_pairs"].min(), table["n_pairs"].max()
    assert lo < hi
    assert [ax.get_title() for ax in axes] == [f"N = {n} ({lo}-{hi} seed pairs)" for n in (15, 30)]
    assert [t.get_text() for t in axes[0].get_yticklabels()] == list(VARIANTS)
    for ax, n in zip(axes, (15, 30)):
        rows = table[table["n_objects"] == n]
        (points,) = [c for c in ax.collections if c.get_gid() == f"diff:N={n}"]
        np.testing.assert_array_equal(points.get_offsets()[:, 0], rows["diff"])
        np.testing.assert_array_equal(points.get_offsets()[:, 1], [0, 1, 2])  # base on top
        (bars,) = [c for c in ax.collections if c.get_gid() == f"ci:N={n}"]
        ends = np.array([seg[:, 0] for seg in bars.get_segments()])
        np.testing.assert_array_equal(ends, rows[["diff_lo", "diff_hi"]].to_numpy())
        (zero,) = [line for line in ax.get_lines() if line.get_gid() == f"zero:N={n}"]
        assert list(zero.get_xdata()) == [0, 0]
    assert axes[0].get_ylim()[0] > axes[0].get_ylim()[1]  # inverted: first row at the top
    assert "B − A per variant" in fig.texts[0].get_text()
    written = write_robustness_figure(table, tmp_path / "forest.png")
    assert [p.name for p in written] == ["forest.png", "forest.svg"]
    assert all(p.stat().st_size > 0 for p in written)
    plot_robustness(table.iloc[:0])  # an empty table draws a note, no error


# ---- the command on real folders ----


def listing(folder: Path) -> dict[str, float]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def small_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("robustness") / "out"
    code, _, err = run_cli("sweep", SMALL, "--agents", "oracle,binary-t075", "--objects", "15",
                           "--seeds", "3", "--jobs", "1", "--no-progress", "--no-figures",
                           "--out", out)  # fmt: skip
    assert code == 0, err
    return out


def check_json_against_episodes(rows: list[dict], episodes: pd.DataFrame) -> None:
    if "variant" not in episodes:
        episodes = episodes.assign(variant="base")
    expected = expected_table(episodes, "oracle", "binary-t075", "safe_mission")
    assert len(rows) == len(expected)
    for row, want in zip(rows, expected):
        assert tuple(row)[: len(ISSUE_KEYS)] == ISSUE_KEYS
        assert (row["variant"], row["n_objects"], row["n_pairs"]) == (
            want["variant"], want["n_objects"], want["n_pairs"])  # fmt: skip
        assert row["diff"] == pytest.approx(want["diff"])
        assert row["diff_ci95"] == pytest.approx(list(want["ci"]))
        assert row["p_value"] == pytest.approx(want["p_value"])
        assert row["p_holm"] == pytest.approx(want["p_holm"])
        if math.isnan(want["kendall_tau"]):
            assert row["kendall_tau"] is None
        else:
            assert row["kendall_tau"] == pytest.approx(want["kendall_tau"])


def test_command_on_a_folder_without_variants(small_folder):
    before = listing(small_folder)
    code, out, err = run_cli("robustness", small_folder, "--agents", "oracle,binary-t075")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("safe_mission (higher is better): B = binary-t075 against A")
    assert lines[3].startswith("base ") and len([x for x in lines if x.startswith("base")]) == 1
    assert lines[-1].startswith("N=15: ") and "after Holm (alpha 0.05)" in lines[-1]
    code, out, err = run_cli("robustness", small_folder, "--agents", "oracle,binary-t075",
                             "--json")  # fmt: skip
    assert code == 0, err
    rows = json.loads(out)
    assert isinstance(rows, list) and [r["variant"] for r in rows] == ["base"]
    check_json_against_episodes(rows, pd.read_csv(small_folder / "episodes.csv"))
    assert listing(small_folder) == before  # a read-only command wrote nothing


def test_command_writes_the_figure_only_when_asked(small_folder, tmp_path):
    target = tmp_path / "forest.png"
    code, out, err = run_cli("robustness", small_folder, "--agents", "oracle,binary-t075",
                             "--figure", target)  # fmt: skip
    assert code == 0, err
    assert target.exists() and target.with_suffix(".svg").exists()
    assert out.splitlines()[-1] == f"figure: {target}, {target.with_suffix('.svg')}"
    code, out, _ = run_cli("robustness", small_folder, "--agents", "oracle,binary-t075",
                           "--json", "--figure", tmp_path / "again.svg")  # fmt: skip
    assert code == 0 and json.loads(out)  # stdout stays one JSON document
    assert (tmp_path / "again.png").exists()


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--agents", "oracle"], "--agents"),
        (["--agents", "oracle,oracle"], "--agents"),
        (["--agents", "oracle,binary-t075,yolov8-aot-m0"], "--agents"),
        (["--agents", "oracle,ghost"], "ghost not in"),
        (["--agents", "oracle,binary-t075", "--metric", "time"], "--metric"),
        (["--agents", "oracle,binary-t075", "--objects", "30"], "30 not in"),
        (["--agents", "oracle,binary-t075", "--objects", "x"], "--objects"),
        (["--agents", "oracle,binary-t075", "--figure", "missing/f.png"], "does not exist"),
        (["--agents", "oracle,binary-t075", "--figure", "f.pdf"], "--figure"),
        ([], "--agents"),
    ],
)
def test_command_bad_input_is_one_line(small_folder, extra, needle):
    before = listing(small_folder)
    code, out, err = run_cli("robustness", small_folder, *extra)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert listing(small_folder) == before


def test_command_refuses_folders_it_cannot_read(tmp_path):
    code, out, err = run_cli("robustness", tmp_path, "--agents", "a,b")
    assert code == 2 and out == "" and "results.sqlite" in err
    assert len(err.strip().splitlines()) == 1
    ResultStore(tmp_path / "empty", scenario_hash="0" * 64, scenario_name="empty").close()
    code, out, err = run_cli("robustness", tmp_path / "empty", "--agents", "a,b")
    assert code == 2 and out == "" and "no episodes" in err
    assert len(err.strip().splitlines()) == 1


VARY_LANDED = "vary" in inspect.getsource(navsim.study.scenario)


@pytest.mark.skipif(not VARY_LANDED, reason="[sweep.vary] (issue 18, part 1) not built yet")
def test_command_on_a_folder_with_variants(tmp_path):
    out = tmp_path / "out"
    code, _, err = run_cli("sweep", SMALL, "--agents", "oracle,binary-t075", "--objects", "15",
                           "--seeds", "3", "--jobs", "1", "--no-progress", "--no-figures",
                           "--vary", "perception.range_m=20,40", "--out", out)  # fmt: skip
    assert code == 0, err
    code, text, err = run_cli("robustness", out, "--agents", "oracle,binary-t075", "--json")
    assert code == 0, err
    rows = json.loads(text)
    assert rows[0]["variant"] == "base" and len({r["variant"] for r in rows}) == len(rows) == 3
    assert rows[0]["kendall_tau"] is None
    episodes = pd.read_csv(out / "episodes.csv")  # the issue: recomputed from episodes.csv
    assert "variant" in episodes
    check_json_against_episodes(rows, episodes)
    data = read_sweep(out)
    every = data.all_episodes if hasattr(data, "all_episodes") else data.episodes
    assert variants_of(every) == [r["variant"] for r in rows]
    code, text, err = run_cli("robustness", out, "--agents", "oracle,binary-t075")
    assert code == 0, err
    assert text.splitlines()[-1].startswith("N=15: ") and "of 3 variants" in text
