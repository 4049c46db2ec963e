import json
import shutil
import subprocess
import sys

import pytest

from navsim.cli.main import main

REQUIRED = {
    "outcome", "completed", "unsafe", "collided", "intruded", "safe_mission", "time_s",
    "path_length_m", "replans", "min_dist_ood_m", "wall_s",
}  # fmt: skip


def test_run_json_prints_one_record(capsys):
    assert main(["run", "--agent", "oracle", "--objects", "15", "--seed", "3", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    record = json.loads(out[0])
    assert REQUIRED <= record.keys()
    assert record["n_objects"] == 15 and record["seed"] == 3 and record["agent"] == "oracle"


def test_run_prints_a_readable_summary(capsys):
    assert main(["run", "--objects", "15", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "oracle  N=15  seed=1" in out and "closest surface" in out


def test_run_writes_a_trace(tmp_path):
    trace = tmp_path / "t.json"
    assert main(["run", "--objects", "15", "--seed", "2", "--trace", str(trace)]) == 0
    assert json.loads(trace.read_text())["steps"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--agent", "no-such-agent"], "no-such-agent"),
        (["run", "--objects", "-1"], "--objects"),
        (["run", "--seed", "1.5"], "--seed"),
        (["run", "--seed", "abc"], "--seed"),
        (["run", "--bogus"], "--bogus"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, needle, capsys, tmp_path):
    assert main([*argv, "--trace", str(tmp_path / "t.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "t.json").exists()


def test_console_script_help():
    exe = shutil.which("navsim")
    assert exe is not None
    out = subprocess.run([exe, "run", "--help"], capture_output=True, text=True, check=True)
    assert "--objects" in out.stdout and "--trace" in out.stdout


def test_run_check_plans_validates_every_plan_with_ompl(capsys):
    assert main(["run", "--agent", "yolov8-aot-m1", "--objects", "30", "--seed", "1",
                 "--check-plans"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "plans valid under OMPL's checker" in err


def test_run_flies_a_scenario_files_parameters(capsys, tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text('[agents]\noracle = "oracle"\n[scoring]\ntime_limit_s = 5.0\n')
    assert main(["run", "--scenario", str(scenario), "--objects", "0", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["outcome"] == "timeout" and record["time_s"] == 5.0
    assert main(["run", "--scenario", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_version_prints_the_installed_distributions_version():
    from importlib.metadata import version

    done = subprocess.run([sys.executable, "-m", "navsim", "--version"], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout.strip() == f"navsim {version('navsim-openset')}"


def test_plot_force_lets_a_subset_replace_the_sweeps_own_figures(tmp_path, capsys):
    from conftest import one_episode_store

    store = one_episode_store(tmp_path / "s")
    figures = store / "figures"
    subset = ["plot", str(store), "--agents", "oracle", "--out-dir", str(figures), "--no-html"]
    assert main(subset) == 2 and not figures.exists()  # refused without --force
    capsys.readouterr()
    assert main([*subset, "--force"]) == 0
    assert any(p.suffix == ".png" for p in figures.iterdir()) and capsys.readouterr().out.strip()


def test_navsim_run_imports_what_it_runs_and_no_more(tmp_path):
    """A command line registers only its own subcommand: no pandas, OMPL or matplotlib."""
    code = (
        "import sys; from navsim.cli.main import main; "
        "code = main(['run', '--objects', '15', '--seed', '0']); "
        "print(code, sorted({m.split('.')[0] for m in sys.modules} "
        "& {'pandas', 'ompl', 'matplotlib', 'gymnasium'}))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "0 []"
