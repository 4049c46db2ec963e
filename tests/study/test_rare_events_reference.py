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
            assert f"z {estimate['z_vs_reference']:+.2f}" in page
            assert (abs(estimate["z_vs_reference"]) < 1.96) == ("disagrees" not in quoted_row(
                page, quoted))  # fmt: skip
    assert f"{data['weighted_cost_ratio']:.2f}x the median wall time" in page
    assert data["weighted_cost_ratio"] <= 1.1


def quoted_row(page: str, quoted: str) -> str:
    """The part of the page from ``quoted`` to the end of its table cell."""
    start = page.index(quoted)
    return page[start : page.index("|", start)]


def test_the_readme_quotes_the_savings_of_split():
    data = json.loads(VALIDATION.read_text())
    cases = sorted(data["cases"], key=lambda case: -case["estimates"]["split"]["probability"])
    quoted = ", ".join(
        f"{case['estimates']['split']['fewer_than_mc']:.2g}x"
        + (" fewer episodes than plain Monte Carlo" if k == 0 else "")
        + f" at {case['estimates']['split']['probability']:.1e}".replace("e-0", "e-")
        for k, case in enumerate(cases)
    )
    assert f"(unbiased; {quoted})" in README.read_text()
