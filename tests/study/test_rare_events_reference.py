"""The rare-event validation the docs quote is the one benchmarks/rare_events.py wrote."""

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VALIDATION = ROOT / "results" / "reference" / "rare-events" / "validation.json"
PAGE = ROOT / "docs" / "how-to" / "rare-events.md"
README = ROOT / "README.md"


def test_the_page_quotes_the_validation_file():
    data = json.loads(VALIDATION.read_text())
    page = " ".join(PAGE.read_text().split())
    for case in data["cases"]:
        reference = case["reference"]
        low, high = reference["ci95"]
        assert f"{reference['probability']:.2g} [{low:.2g}, {high:.2g}]" in page
        for estimate in case["estimates"].values():
            low, high = estimate["ci95"]
            quoted = f"{estimate['probability']:.2g} [{low:.2g}, {high:.2g}] from "
            assert quoted + f"{estimate['episodes']:,} episodes" in page
            inside = low <= reference["probability"] <= high
            assert inside == estimate["reference_inside"]
            assert f"{estimate['fewer_than_mc']:.2g}x the episodes" in page
    assert f"{data['weighted_cost_ratio']:.2f}x the median wall time" in page
    assert data["weighted_cost_ratio"] <= 1.1


def test_the_readme_quotes_the_savings_of_the_chosen_settings():
    data = json.loads(VALIDATION.read_text())
    savings = sorted(case["estimates"]["ce"]["fewer_than_mc"] for case in data["cases"])
    assert f"so far {savings[0]:.2g}-{savings[-1]:.2g}x fewer episodes" in README.read_text()
