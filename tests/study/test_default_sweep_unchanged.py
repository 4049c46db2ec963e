"""With every opt-in sensing field at its default, the default sweep is what it was before.

The fixture was made by the code before those fields existed (tests/fixtures/README.md has the
command and the commit). A byte-identical episodes.csv means the same worlds, the same random
draws in the same order, the same records and the same scenario hash.
"""

from conftest import FIXTURES

from navsim.cli.main import main
from navsim.study.scenario import DEFAULT_SCENARIO

FIXTURE = FIXTURES / "paper-N30-60-seeds2-episodes.csv"


def test_the_default_sweep_reproduces_the_fixture_byte_for_byte(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["sweep", str(DEFAULT_SCENARIO), "--objects", "30,60", "--seeds", "2"]
    argv += ["--jobs", "1", "--no-progress", "--no-figures", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert (out / "episodes.csv").read_bytes() == FIXTURE.read_bytes()
