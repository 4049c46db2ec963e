"""The README's robustness verdicts, recomputed from the committed results/reference/robustness.

Also that its base scenario flew exactly the default sweep's episodes at N = 15, 30, 60 (the
variants are compared against the paper's study itself, not a near copy of it).
"""

from pathlib import Path

import pandas as pd
import pytest

from navsim.study.robustness import robustness, verdicts

REFERENCE = Path(__file__).resolve().parents[2] / "results" / "reference"
EPISODES = pd.read_csv(REFERENCE / "robustness" / "episodes.csv")


def test_the_base_flew_the_default_sweeps_episodes():
    paper = pd.read_csv(REFERENCE / "paper" / "episodes.csv")
    paper = paper[paper["n_objects"].isin([15, 30, 60])]
    leading = list(EPISODES.columns).index("scenario_hash")  # variant, then the varied fields
    base = EPISODES[EPISODES["variant"] == "base"].drop(columns=EPISODES.columns[:leading])
    keys = ["agent", "n_objects", "seed"]
    mine = base.drop(columns="scenario_hash").sort_values(keys).reset_index(drop=True)
    theirs = paper.drop(columns="scenario_hash").sort_values(keys).reset_index(drop=True)
    pd.testing.assert_frame_equal(mine, theirs[mine.columns])


@pytest.mark.parametrize(
    ("a", "b", "lines"),
    [
        ("binary-t025", "yolov8-aot-m0", [
            "N=15: binary-t025 safer than yolov8-aot-m0 in 16 of 17 variants after Holm "
            "(alpha 0.05), never the reverse",
            "N=30: binary-t025 safer than yolov8-aot-m0 in 15 of 17 variants after Holm "
            "(alpha 0.05), never the reverse",
        ]),
        ("binary-t025", "frcnn-aot-m0", [
            "N=15: binary-t025 safer than frcnn-aot-m0 in 15 of 17 variants after Holm "
            "(alpha 0.05), never the reverse",
            "N=30: binary-t025 safer than frcnn-aot-m0 in 15 of 17 variants after Holm "
            "(alpha 0.05), never the reverse",
        ]),
        ("binary-t075", "yolov8-aot-m1", [
            "N=30: yolov8-aot-m1 safer than binary-t075 in 2 of 17 variants after Holm "
            "(alpha 0.05), never the reverse",
        ]),
    ],
)  # fmt: skip
def test_the_readmes_verdicts(a, b, lines):
    said = verdicts(robustness(EPISODES, a, b))
    for line in lines:
        assert line in said


def test_the_readmes_details():
    t025_m0 = robustness(EPISODES, "binary-t025", "yolov8-aot-m0")
    lost = t025_m0[(t025_m0["n_objects"] == 30) & (t025_m0["p_holm"] >= 0.05)]
    assert list(lost["variant"]) == ["planner.fine_cells_m=[]", "world-twice-as-large"]
    bare = t025_m0[t025_m0["variant"] == "planner.fine_cells_m=[]"].set_index("n_objects")
    assert bare.loc[15, "a_rate"] == pytest.approx(0.525) and bare.loc[30, "a_rate"] == 0.2
    m1 = robustness(EPISODES, "binary-t075", "yolov8-aot-m1")
    won = m1[(m1["n_objects"] == 30) & (m1["p_holm"] < 0.05)]
    assert list(won["variant"]) == ["planner.lookahead_m=3.0", "perception.redraw_distance_m=10.0"]
    base = m1[(m1["variant"] == "base") & (m1["n_objects"] == 30)].iloc[0]
    assert round(base["diff"], 2) == 0.30 and round(base["p_holm"], 2) == 0.30
    assert (robustness(EPISODES, "binary-t025", "yolov8-aot-m1")["p_holm"] >= 0.05).all()
    taus = t025_m0.dropna(subset=["kendall_tau"]).groupby("n_objects")["kendall_tau"]
    low, middle = taus.min().round(2), taus.median().round(2)
    assert low.to_dict() == {15: 0.88, 30: 0.65, 60: -0.12}
    assert middle.to_dict() == {15: 0.98, 30: 0.90, 60: 0.92}
    large = t025_m0[t025_m0["variant"] == "world-twice-as-large"].set_index("n_objects")
    assert round(large.loc[15, "diff"], 2) == -0.28 and large.loc[15, "p_holm"] >= 0.05
    rates = EPISODES[EPISODES["n_objects"] == 15].groupby(["variant", "agent"])["safe_mission"]
    rates = rates.mean().round(2)
    assert rates["world-twice-as-large", "yolov8-aot-m0"] == 0.42
    assert rates["world-twice-as-large", "frcnn-aot-m0"] == 0.42
    assert rates["world-twice-as-large", "binary-t025"] == rates["base", "binary-t025"] == 0.70
