import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from navsim.study.report import (
    BOOTSTRAP_RESAMPLES,
    UNSAFE_CAUSES,
    episode_table,
    format_causes,
    format_summary,
    median_interval,
    summarize,
    wilson_interval,
    write_exports,
)


def wilson_by_hand(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson (1927): (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    [
        (0, 40, 0.0, 0.0876),
        (20, 40, 0.352, 0.648),
        (40, 40, 0.9124, 1.0),
        # Newcombe (1998), Statistics in Medicine 17:857, worked examples, score method
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
        (29, 29, 0.8830, 1.0),
    ],
)
def test_wilson_matches_textbook_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 40, 263])
def test_wilson_matches_scipy_and_the_formula(n):
    for k in range(n + 1):
        lo, hi = wilson_interval(k, n)
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12)
        assert (lo, hi) == pytest.approx(wilson_by_hand(k, n), abs=1e-9)
        assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_without_trials_is_nan():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


TIMES = np.array([31.2, 25.9, 40.4, 33.3, 28.7, 35.1, 30.6, 29.4, 45.0, 27.8, 32.2])


def test_median_interval_is_deterministic_and_brackets_the_median():
    lo, hi = median_interval(TIMES)
    assert (lo, hi) == median_interval(TIMES.copy())
    assert lo < np.median(TIMES) < hi
    assert TIMES.min() <= lo and hi <= TIMES.max()


def test_median_interval_is_a_plain_percentile_bootstrap():
    # the same resamples drawn by hand: B rows of n indices from default_rng(0)
    rng = np.random.default_rng(0)
    index = rng.integers(0, len(TIMES), (BOOTSTRAP_RESAMPLES, len(TIMES)))
    medians = np.median(TIMES[index], axis=1)
    expected = np.quantile(medians, [0.025, 0.975])
    assert median_interval(TIMES) == pytest.approx(tuple(expected), abs=1e-12)


def test_median_interval_edge_cases():
    assert all(math.isnan(v) for v in median_interval(np.array([])))
    assert all(math.isnan(v) for v in median_interval(np.array([12.0])))
    assert median_interval(np.array([12.0, 12.0, 12.0])) == (12.0, 12.0)
    lo, hi = median_interval(np.array([10.0, 20.0]))
    assert 10.0 <= lo <= hi <= 20.0


def episode(agent, n, seed, *, completed=True, unsafe=False, collided=False, time_s=20.0,
            flown=80.0, truth=76.0, status="ok", stuck_since=None, cause=None):  # fmt: skip
    outcome = "goal" if completed else ("collision" if collided else "timeout")
    if stuck_since is not None:
        outcome = "stuck"
    return {
        "scenario_hash": "h", "agent": agent, "model": agent, "n_objects": n, "seed": seed,
        "outcome": outcome, "completed": completed, "unsafe": unsafe, "collided": collided,
        "intruded": unsafe and not collided, "safe_mission": completed and not unsafe,
        "time_s": time_s, "stuck_since_s": stuck_since, "path_length_m": flown,
        "escape_time_s": 2.0,
        "collision_cause": cause if collided else None,
        "intrusion_cause": cause if unsafe and not collided else None,
        "truth_feasible": truth == truth, "truth_path_m": truth,
        "truth_min_time_s": 19.3 if truth == truth else math.nan,
        "planner_s": 0.01, "wall_s": 0.05, "finished_at": "2024-01-01T00:00:00+00:00",
        "status": status, "error": None,
    }  # fmt: skip


@pytest.fixture
def episodes() -> pd.DataFrame:
    rows = [
        episode("oracle", 15, 0, time_s=20.0, flown=76.0),
        episode("oracle", 15, 1, time_s=22.0, flown=80.0),
        episode("oracle", 15, 2, time_s=24.0, flown=78.0),
        episode("oracle", 15, 3, completed=False, time_s=120.0, flown=30.0, stuck_since=30.0),
        episode("m0", 15, 0, time_s=30.0, flown=95.0, unsafe=True, cause="misclassified"),
        episode("m0", 15, 1, time_s=33.0, flown=100.0),
        episode(
            "m0",
            15,
            2,
            completed=False,
            unsafe=True,
            collided=True,
            time_s=5.0,
            flown=9.0,
            cause="missed",
        ),  # fmt: skip
        episode("m0", 15, 3, time_s=40.0, flown=90.0, truth=math.nan),
        episode("m0", 15, 4, status="error"),  # never counted
        episode("oracle", 30, 0, time_s=25.0),
    ]
    frame = pd.DataFrame(rows)
    for column in ("completed", "unsafe", "collided", "intruded", "safe_mission", "truth_feasible"):
        frame[column] = frame[column].astype("boolean")  # as ResultStore.episodes() gives
    error = frame["status"] == "error"
    frame.loc[error, ["completed", "unsafe", "time_s", "path_length_m"]] = pd.NA
    return frame


def test_summarize_rates_times_relative_time_and_spl(episodes):
    summary = summarize(episodes, agents=["oracle", "m0"], baseline="oracle")
    assert list(zip(summary["agent"], summary["n_objects"])) == [
        ("oracle", 15), ("oracle", 30), ("m0", 15),
    ]  # fmt: skip
    oracle, m0 = summary.iloc[0], summary.iloc[2]
    assert oracle["episodes"] == 4 and m0["episodes"] == 4  # the error row is left out
    assert oracle["completion_rate"] == 0.75
    assert (oracle["completion_lo"], oracle["completion_hi"]) == wilson_interval(3, 4)
    assert m0["unsafe_rate"] == 0.5 and m0["collision_rate"] == 0.25
    assert m0["safe_mission_rate"] == 0.5
    assert (m0["safe_mission_lo"], m0["safe_mission_hi"]) == wilson_interval(2, 4)
    assert oracle["median_time_s"] == 22.0 and m0["median_time_s"] == 33.0
    assert (m0["median_time_lo"], m0["median_time_hi"]) == median_interval(
        np.array([30.0, 33.0, 40.0])
    )
    # paired: seeds where both completed are 0 and 1 (oracle failed seed 3): 30/20, 33/22
    assert oracle["relative_time"] == 1.0 and oracle["relative_pairs"] == 3
    assert m0["relative_time"] == pytest.approx(1.5) and m0["relative_pairs"] == 2
    # SPL over seeds whose truth has a path: completed x truth / max(flown, truth)
    assert oracle["spl"] == pytest.approx((1.0 + 76 / 80 + 76 / 78 + 0.0) / 4)
    assert m0["spl"] == pytest.approx((76 / 95 + 76 / 100 + 0.0) / 3)
    assert m0["spl_episodes"] == 3
    assert summary["spl"].between(0, 1).all()
    text = format_summary(summary)
    assert len(text.splitlines()) == 2 + len(summary)
    assert "0.75 [" in text


def test_summarize_ends_causes_feasibility_and_escape_share_by_hand(episodes):
    summary = summarize(episodes, agents=["oracle", "m0"]).set_index(["agent", "n_objects"])
    oracle, m0 = summary.loc[("oracle", 15)], summary.loc[("m0", 15)]
    assert oracle["stuck_rate"] == 0.25 and oracle["timeout_rate"] == 0.0
    assert (oracle["stuck_lo"], oracle["stuck_hi"]) == wilson_interval(1, 4)
    assert m0["stuck_rate"] == 0.0 and m0["timeout_rate"] == 0.0
    # why m0 was unsafe: one intrusion (misclassified), one collision (missed)
    assert m0["unsafe_intrusion_misclassified_rate"] == 0.25
    assert m0["unsafe_collision_missed_rate"] == 0.25
    parts = summary[[f"unsafe_{cause}_rate" for cause in UNSAFE_CAUSES]]
    np.testing.assert_allclose(parts.sum(axis=1), summary["unsafe_rate"])
    # m0's seed 3 has no ground-truth path: the feasible rates count seeds 0..2
    assert m0["feasible_worlds"] == 3 and oracle["feasible_worlds"] == 4
    assert m0["completion_feasible_rate"] == pytest.approx(2 / 3)
    assert (m0["completion_feasible_lo"], m0["completion_feasible_hi"]) == wilson_interval(2, 3)
    assert m0["unsafe_feasible_rate"] == pytest.approx(2 / 3)
    # way-out flight over flight time; a stuck episode flew only until it came to rest
    assert oracle["escape_share"] == pytest.approx(4 * 2.0 / (20 + 22 + 24 + 30))
    text = format_causes(summary.reset_index())
    assert len(text.splitlines()) == 2 + len(summary)
    assert "3/4" in text


def test_summarize_sct_by_hand(episodes):
    summary = summarize(episodes, agents=["oracle", "m0"], baseline="oracle")
    oracle, m0 = summary.iloc[0], summary.iloc[2]
    # completed x T* / max(T, T*) over seeds with a truth path, failures counting 0
    assert oracle["sct"] == pytest.approx((19.3 / 20 + 19.3 / 22 + 19.3 / 24 + 0.0) / 4)
    assert m0["sct"] == pytest.approx((19.3 / 30 + 19.3 / 33 + 0.0) / 3)
    assert (oracle["sct_episodes"], m0["sct_episodes"]) == (4, 3)
    # a flight faster than T* (a shortcut the truth's margins forbid) counts 1, not more
    fast = episodes.copy()
    fast.loc[fast["agent"] == "oracle", "time_s"] = 15.0
    assert summarize(fast, agents=["oracle"]).iloc[0]["sct"] == pytest.approx(3 / 4)
    # a store written before SCT: no column, no SCT
    old = summarize(episodes.drop(columns="truth_min_time_s"))
    assert old["sct"].isna().all() and (old["sct_episodes"] == 0).all()
    # ... or one resumed since: SCT only over the same seeds as SPL, or not at all
    resumed = episodes.copy()
    resumed.loc[(resumed["agent"] == "oracle") & (resumed["seed"] == 0), "truth_min_time_s"] = (
        math.nan
    )
    mixed = summarize(resumed, agents=["oracle", "m0"]).set_index(["agent", "n_objects"])
    assert math.isnan(mixed.loc[("oracle", 15), "sct"]) and mixed.loc[("m0", 15), "sct"] > 0
    assert "SCT" in format_summary(summary).splitlines()[0]


def test_summarize_without_baseline_or_with_only_errors(episodes):
    summary = summarize(episodes)
    assert list(summary["agent"].unique()) == ["m0", "oracle"]
    assert summary["relative_time"].isna().all()
    only_errors = episodes[episodes["status"] == "error"]
    assert summarize(only_errors, baseline="oracle").empty


def test_episode_table_drops_timings_and_orders_agents(episodes):
    table = episode_table(episodes.sample(frac=1.0, random_state=3), ["oracle", "m0"])
    assert "wall_s" not in table and "planner_s" not in table and "finished_at" not in table
    assert list(table["agent"]) == ["oracle"] * 5 + ["m0"] * 5
    assert list(table["seed"][:5]) == [0, 1, 2, 3, 0]
    assert list(table["n_objects"][:5]) == [15, 15, 15, 15, 30]


def test_write_exports_writes_the_tables(episodes, tmp_path):
    summary = summarize(episodes, baseline="oracle")
    written = write_exports(tmp_path, episodes, summary, ["oracle", "m0"])
    names = {p.name for p in written}
    assert {"episodes.csv", "summary.csv", "timings.csv"} <= names
    assert not list(tmp_path.glob("*.tmp"))
    back = pd.read_csv(tmp_path / "episodes.csv")
    assert len(back) == len(episodes) and "wall_s" not in back
    assert len(pd.read_csv(tmp_path / "summary.csv")) == len(summary)
    assert list(pd.read_csv(tmp_path / "timings.csv").columns) == [
        "agent", "n_objects", "seed", "planner_s", "wall_s",
    ]  # fmt: skip
