"""Paired comparisons: McNemar, Newcombe's paired interval and Holm against reference values."""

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

from navsim.cli.main import main
from navsim.study.compare import (
    COLUMNS,
    compare,
    format_comparison,
    holm,
    json_rows,
    mcnemar_exact,
    newcombe_paired,
    scenario_references,
    sweep_comparisons,
)
from navsim.study.report import median_interval
from navsim.study.scenario import load_scenario
from navsim.study.store import ResultStore
from navsim.study.sweep import run_sweep

Z = 1.959963984540054  # the 97.5% normal quantile

JSON_KEYS = ("n_objects", "agent_a", "agent_b", "metric", "n_pairs", "a_rate", "b_rate", "diff",
             "diff_ci95", "discordant_ab", "discordant_ba", "p_value", "p_holm")  # fmt: skip


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def test_mcnemar_by_hand():
    # two-sided exact: 2 x P(X <= min) for X ~ Binomial(b + c, 1/2), capped at 1
    assert mcnemar_exact(0, 5) == pytest.approx(2 * 0.5**5)  # all discordant one way
    assert mcnemar_exact(5, 0) == pytest.approx(2 * 0.5**5)
    assert mcnemar_exact(1, 7) == pytest.approx(2 * (1 + 8) / 2**8)  # = 0.0703125
    assert mcnemar_exact(0, 1) == 1.0 and mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(0, 0) == 1.0  # no discordant pair: no evidence at all
    # Cavo et al. (2012), in Fagerland, Lydersen & Laake (2014): b = 6, c = 16: p = 0.052
    tail = sum(math.comb(22, k) for k in range(7))
    assert tail == 110056
    assert mcnemar_exact(6, 16) == pytest.approx(2 * tail / 2**22, rel=1e-12)
    assert round(mcnemar_exact(6, 16), 3) == 0.052
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    p = k / n
    centre = p + Z * Z / (2 * n)
    half = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n))
    return (centre - half) / (1 + Z * Z / n), (centre + half) / (1 + Z * Z / n)


def test_newcombe_matches_the_published_example():
    # Fagerland, Lydersen & Laake (2014), complete response before/after consolidation therapy
    # (Cavo et al. 2012): 59, 6, 16, 80 -> -0.0621 (95% CI -0.1186 to -0.0046)
    lo, hi = newcombe_paired(59, 6, 16, 80)
    assert (6 - 16) / 161 == pytest.approx(-0.0621, abs=5e-5)
    assert lo == pytest.approx(-0.1186, abs=5e-5) and hi == pytest.approx(-0.0046, abs=5e-5)


def test_newcombe_with_no_discordant_pairs():
    # all 20 pairs both had the event: p1 = p2 = 1, a margin is empty so phi = 0, and each
    # bound is the Wilson distance from 1: z^2 / (n + z^2)
    lo, hi = newcombe_paired(20, 0, 0, 0)
    assert hi == pytest.approx(Z * Z / (20 + Z * Z), abs=1e-12)
    assert lo == pytest.approx(-Z * Z / (20 + Z * Z), abs=1e-12)
    assert round(hi, 4) == 0.1611  # Newcombe (1998): Wilson interval of 0/20 is 0 to 0.1611
    # 10 both, 10 neither: p1 = p2 = 1/2, A = 100 > n/2 so phi = (100 - 10) / 100 = 0.9 and
    # each bound is d -+ w sqrt(2 - 2 phi), w the Wilson half-width at 10/20
    w = 0.5 - wilson_by_hand(10, 20)[0]
    lo, hi = newcombe_paired(10, 0, 0, 10)
    assert hi == pytest.approx(w * math.sqrt(2 - 2 * 0.9), abs=1e-12)
    assert lo == pytest.approx(-w * math.sqrt(2 - 2 * 0.9), abs=1e-12)


def test_newcombe_with_every_pair_discordant_one_way():
    # 15 pairs, all first-only: p1 = 1, p2 = 0, phi = 0 (empty margins): the lower bound is
    # 1 - sqrt((1 - l1)^2 + u2^2) = 1 - sqrt(2) z^2 / (n + z^2), the upper bound 1
    lo, hi = newcombe_paired(0, 15, 0, 0)
    assert lo == pytest.approx(1 - math.sqrt(2) * Z * Z / (15 + Z * Z), abs=1e-12)
    assert hi == 1.0
    lo, hi = newcombe_paired(0, 0, 15, 0)  # the mirror image
    assert hi == pytest.approx(-(1 - math.sqrt(2) * Z * Z / (15 + Z * Z)), abs=1e-12)
    assert lo == -1.0


def test_newcombe_negative_correlation_by_hand():
    # 1, 1, 7, 12 (Bentur et al. 2009): A = 12 - 7 = 5 <= n/2 = 10.5, so phi = 0 and the
    # interval is the plain square-and-add of the two Wilson intervals
    n = 21
    p1, p2 = 2 / n, 8 / n
    l1, u1 = wilson_by_hand(2, n)
    l2, u2 = wilson_by_hand(8, n)
    lo, hi = newcombe_paired(1, 1, 7, 12)
    assert lo == pytest.approx(p1 - p2 - math.hypot(p1 - l1, u2 - p2), abs=1e-12)
    assert hi == pytest.approx(p1 - p2 + math.hypot(p2 - l2, u1 - p1), abs=1e-12)
    # A < 0: phi = A / sqrt(product of margins) enters as is (2, 8, 9, 1; A = 2 - 72 = -70)
    a, b, c, d = 2, 8, 9, 1
    n = a + b + c + d
    phi = (a * d - b * c) / math.sqrt((a + b) * (c + d) * (a + c) * (b + d))
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_by_hand(a + b, n)
    l2, u2 = wilson_by_hand(a + c, n)
    lo, hi = newcombe_paired(a, b, c, d)
    x, y = p1 - l1, u2 - p2
    assert lo == pytest.approx(p1 - p2 - math.sqrt(x * x + y * y - 2 * phi * x * y), abs=1e-12)
    x, y = p2 - l2, u1 - p1
    assert hi == pytest.approx(p1 - p2 + math.sqrt(x * x + y * y - 2 * phi * x * y), abs=1e-12)


def test_newcombe_edge_cases():
    assert all(math.isnan(v) for v in newcombe_paired(0, 0, 0, 0))
    with pytest.raises(ValueError):
        newcombe_paired(1, -1, 0, 0)
    rng = np.random.default_rng(7)
    for _ in range(300):  # always a valid interval around the estimate, inside [-1, 1]
        cells = rng.integers(0, 12, 4)
        if cells.sum() == 0:
            continue
        lo, hi = newcombe_paired(*cells)
        d = (cells[1] - cells[2]) / cells.sum()
        assert -1.0 <= lo <= d <= hi <= 1.0


def test_holm_against_references():
    # by hand: sorted 0.005 x4, 0.01 x3, 0.03 x2, 0.04 x1 -> 0.02, 0.03, 0.06, max(0.04, 0.06)
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # R: p.adjust(c(0.01, 0.02, 0.03, 0.04, 0.05), "holm") = 0.05 0.08 0.09 0.09 0.09
    np.testing.assert_allclose(holm([0.01, 0.02, 0.03, 0.04, 0.05]), [0.05, 0.08, 0.09, 0.09, 0.09])
    np.testing.assert_allclose(holm([0.5, 0.6]), [1.0, 1.0])  # capped at 1
    np.testing.assert_allclose(holm([0.2]), [0.2])  # a family of one is unadjusted
    adjusted = holm([0.01, math.nan, 0.04])  # NaN rows are outside the family (m = 2)
    np.testing.assert_allclose(adjusted, [0.02, math.nan, 0.04])
    assert holm([]).shape == (0,)
    with pytest.raises(ValueError):
        holm([1.5])


def test_holm_controls_the_family_wise_error_under_the_null():
    rng = np.random.default_rng(3)
    uniform = rng.uniform(size=(20000, 8))
    rejected = np.array([np.any(holm(row) < 0.05) for row in uniform])
    # family-wise error <= 5% (Bonferroni-like bound; independent nulls give ~ 1 - 0.95^... )
    assert rejected.mean() <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / len(rejected))
    assert rejected.mean() > 0.03  # and it is not trivially conservative


def episodes_of(outcomes: dict[str, list[tuple[int, int, bool, float | None]]]) -> pd.DataFrame:
    """Store-like rows: agent -> [(N, seed, safe_mission, completion time or None)]."""
    rows = []
    for agent, items in outcomes.items():
        for n, seed, safe, time_s in items:
            completed = time_s is not None
            rows.append({
                "agent": agent, "n_objects": n, "seed": seed, "status": "ok",
                "completed": completed, "safe_mission": safe, "unsafe": not safe,
                "collided": False, "time_s": time_s if completed else 120.0,
            })  # fmt: skip
    frame = pd.DataFrame(rows)
    for column in ("completed", "safe_mission", "unsafe", "collided"):
        frame[column] = frame[column].astype("boolean")
    return frame


def test_compare_pairs_seeds_and_orients_b_minus_a():
    a = [(15, s, True, 20.0 + s) for s in range(10)]
    b = [(15, s, s < 3, 30.0 + 2 * s) for s in range(10)] + [(15, 10, False, None)]  # unpaired
    b += [(30, s, True, 25.0) for s in range(4)]  # A never flew N = 30: no row
    table = compare(episodes_of({"A": a, "B": b}), [("A", "B")])
    assert list(table.columns) == list(COLUMNS) and len(table) == 1
    row = table.iloc[0]
    assert (row["agent_a"], row["agent_b"], row["n_objects"], row["n_pairs"]) == ("A", "B", 15, 10)
    assert row["a_rate"] == 1.0 and row["b_rate"] == 0.3 and row["diff"] == pytest.approx(-0.7)
    assert (row["discordant_ab"], row["discordant_ba"]) == (7, 0)
    assert row["p_value"] == pytest.approx(2 * 0.5**7)
    assert (row["diff_lo"], row["diff_hi"]) == newcombe_paired(3, 0, 7, 0)  # first = B
    assert row["p_holm"] == row["p_value"]  # one row, one family


def test_compare_time_is_the_paired_median_ratio_with_a_sign_test():
    a = [(15, s, True, 20.0 + s) for s in range(8)] + [(15, 8, False, None)]
    b = [(15, s, True, 1.5 * (20.0 + s) if s != 2 else 19.0) for s in range(9)]
    table = compare(episodes_of({"A": a, "B": b}), [("A", "B")], metric="time")
    row = table.iloc[0]
    ratios = np.array([1.5 if s != 2 else 19.0 / 22.0 for s in range(8)])  # seed 8: A failed
    assert row["n_pairs"] == 8 and row["ratio"] == pytest.approx(np.median(ratios))
    assert (row["ratio_lo"], row["ratio_hi"]) == median_interval(ratios)
    assert (row["discordant_ab"], row["discordant_ba"]) == (1, 7)  # A slower once, B 7 times
    assert row["p_value"] == pytest.approx(stats.binomtest(1, 8, 0.5).pvalue)
    assert row["a_median_s"] == pytest.approx(np.median([20.0 + s for s in range(8)]))
    assert math.isnan(row["diff"]) and math.isnan(row["a_rate"])


def test_holm_runs_over_every_row_of_a_comparison():
    outcomes = {"A": [], "B": [], "C": []}
    for n in (15, 30):
        for s in range(12):
            outcomes["A"].append((n, s, True, 20.0))
            outcomes["B"].append((n, s, s % 2 == 0, 20.0))
            outcomes["C"].append((n, s, s < 11, 20.0))
    table = compare(episodes_of(outcomes), [("A", "B"), ("A", "C")])
    assert list(zip(table["agent_b"], table["n_objects"])) == [
        ("B", 15), ("B", 30), ("C", 15), ("C", 30)
    ]  # fmt: skip
    np.testing.assert_allclose(table["p_holm"], holm(table["p_value"]))
    assert (table["p_holm"] >= table["p_value"]).all()
    text = format_comparison(table)
    assert "Newcombe" in text and "McNemar" in text and "Holm over these 4 rows" in text
    assert len(text.splitlines()) == 3 + 4


def test_sweep_comparisons_make_one_family_per_reference_and_metric():
    outcomes = {a: [(15, s, s % (i + 2) == 0, 20.0 + i) for s in range(6)]
                for i, a in enumerate(["O", "X", "Y"])}  # fmt: skip
    episodes = episodes_of(outcomes)
    table = sweep_comparisons(episodes, ["O", "X", "Y"], ["O", None, "absent", "X"],
                              pairs=[("X", "Y"), ("X", "nobody")])  # fmt: skip
    families = list(dict.fromkeys(table["family"]))
    assert families == ["against O", "against X", "pairs"]
    for _, part in table.groupby(["family", "metric"]):
        np.testing.assert_allclose(part["p_holm"], holm(part["p_value"]))
    against_x = table[(table["family"] == "against X") & (table["metric"] == "safe_mission")]
    assert list(zip(against_x["agent_a"], against_x["agent_b"])) == [("X", "O"), ("X", "Y")]
    pairs = table[table["family"] == "pairs"]
    assert set(zip(pairs["agent_a"], pairs["agent_b"])) == {("X", "Y")}
    assert sweep_comparisons(episodes, ["O"], ["O"]).empty


def test_scenario_references_read_the_stored_text():
    text = '[sweep]\ncompare_to = "b"\ncompare_pairs = [["a", "b"], ["c", "d"]]\n'
    assert scenario_references(text) == (["b"], [("a", "b"), ("c", "d")])
    assert scenario_references('[sweep]\ncompare_to = ["x", "y"]\n') == (["x", "y"], [])
    assert scenario_references("not [ toml") == ([], [])


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare") / "out"
    outcome = run_sweep(load_scenario(SMALL), out, jobs=2, progress=False)
    assert outcome.errors == 0 and outcome.ran == 18
    return out


def test_compare_command_json_rows_re_derive_from_the_episodes(small_sweep):
    code, out, err = run_cli(
        "compare", small_sweep, "--agents", "oracle,binary-t075,yolov8-aot-m0", "--metric",
        "unsafe", "--json",
    )  # fmt: skip
    assert code == 0, err
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 2 * 2  # two agents against the oracle, two N
    store = ResultStore(small_sweep)
    episodes = store.episodes()
    store.close()
    p_values = []
    for row in rows:
        assert set(JSON_KEYS) <= set(row)
        assert row["agent_a"] == "oracle" and row["metric"] == "unsafe"
        a = episodes[(episodes["agent"] == "oracle") & (episodes["n_objects"] == row["n_objects"])]
        b = episodes[(episodes["agent"] == row["agent_b"])
                     & (episodes["n_objects"] == row["n_objects"])]  # fmt: skip
        a, b = a.set_index("seed")["unsafe"], b.set_index("seed")["unsafe"]
        assert row["n_pairs"] == 3
        assert row["discordant_ab"] == int((a & ~b).sum())
        assert row["discordant_ba"] == int((~a & b).sum())
        assert row["diff"] == pytest.approx(b.mean() - a.mean())
        assert row["p_value"] == mcnemar_exact(row["discordant_ab"], row["discordant_ba"])
        assert row["diff_ci95"][0] <= row["diff"] <= row["diff_ci95"][1]
        p_values.append(row["p_value"])
    np.testing.assert_allclose([r["p_holm"] for r in rows], holm(p_values))


def test_compare_command_text_default_and_pairs(small_sweep):
    code, out, err = run_cli("compare", small_sweep)  # default: against the baseline
    assert code == 0, err
    assert "safe_mission" in out and out.count("oracle ") >= 4
    code, out, _ = run_cli("compare", small_sweep, "--pairs", "binary-t075:yolov8-aot-m0",
                           "--metric", "time", "--objects", "15")  # fmt: skip
    assert code == 0 and "B / A" in out
    assert len([line for line in out.splitlines() if line.startswith("binary-t075")]) <= 1


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--agents", "oracle"], "--agents"),
        (["--agents", "oracle,oracle"], "--agents"),
        (["--agents", "oracle,nobody"], "nobody not in"),
        (["--pairs", "oracle"], "--pairs"),
        (["--pairs", "oracle:oracle"], "--pairs"),
        (["--pairs", "oracle:ghost"], "ghost not in"),
        (["--metric", "speed"], "--metric"),
        (["--agents", "oracle,binary-t075", "--pairs", "oracle:binary-t075"], "not allowed"),
    ],
)
def test_compare_command_bad_input_is_one_line(small_sweep, extra, needle):
    code, out, err = run_cli("compare", small_sweep, *extra)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_compare_command_refuses_a_folder_without_a_store(tmp_path):
    code, _, err = run_cli("compare", tmp_path)
    assert code == 2 and "results.sqlite" in err and len(err.strip().splitlines()) == 1


def test_json_rows_turn_nan_into_null():
    table = compare(episodes_of({"A": [(15, 0, True, 20.0)], "B": [(15, 0, True, None)]}),
                    [("A", "B")])  # fmt: skip
    (row,) = json_rows(table)
    assert row["diff_ci95"] == [pytest.approx(v) for v in newcombe_paired(1, 0, 0, 0)]
    assert row["ratio"] is None and row["ratio_ci95"] == [None, None]
    json.dumps(row)  # plain types only
