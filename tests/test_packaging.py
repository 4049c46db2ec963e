import tomllib
from importlib import resources
from pathlib import Path

import navsim
from navsim.perception.library import SHIPPED_DIR
from navsim.study.scenario import DEFAULT_SCENARIO, SCENARIO_DIR

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_for_the_wheel():
    # pyproject lists the packages by hand (the scenarios map to navsim.scenarios); a new
    # subpackage left out of that list would be missing from every wheel
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    package_root = Path(navsim.__file__).parent
    found = {
        ".".join(("navsim", *init.parent.relative_to(package_root).parts))
        for init in package_root.rglob("__init__.py")
    }
    assert set(config["packages"]) == found | {"navsim.scenarios"}
    assert config["package-dir"] == {"navsim.scenarios": "scenarios"}


def test_the_package_data_covers_every_shipped_file():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folder = ROOT / "scenarios"
    shipped = {p.relative_to(folder) for p in folder.rglob("*") if p.suffix in (".toml", ".json")}
    patterns = config["package-data"]["navsim.scenarios"]
    covered = {p.relative_to(folder) for pattern in patterns for p in folder.glob(pattern)}
    assert shipped == covered and Path("paper.toml") in shipped and len(shipped) > 1


def test_shipped_files_are_found_through_importlib_resources():
    root = resources.files("navsim.scenarios")
    assert (root / "paper.toml").is_file() and (root / "perception" / "oracle.toml").is_file()
    assert SCENARIO_DIR == Path(str(root)) and SHIPPED_DIR == SCENARIO_DIR / "perception"
    assert DEFAULT_SCENARIO.read_text() == (root / "paper.toml").read_text()
