import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from navsim.cli.main import main
from navsim.perception.files import read_model_file

EPISODE_KEYS = {"agent", "model", "n_objects", "seed", "outcome", "completed", "unsafe"}


def run_json(capsys, agent, seed="1"):
    assert main(["run", "--agent", agent, "--objects", "60", "--seed", seed, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_run_with_a_shipped_model_by_name(capsys):
    record = run_json(capsys, "yolov8-aot-m1")
    assert EPISODE_KEYS <= set(record)
    assert (record["agent"], record["model"], record["n_objects"], record["seed"]) == (
        "yolov8-aot-m1",
        "yolov8-aot-m1",
        60,
        1,
    )


def test_console_script_from_another_directory(tmp_path):
    script = Path(sys.executable).with_name("navsim")
    command = [str(script)] if script.exists() else [
        sys.executable, "-c", "import sys; from navsim.cli.main import main; sys.exit(main())"
    ]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NAVSIM_MODELS"}
    done = subprocess.run(
        [*command, "run", "--agent", "yolov8-aot-m1", "--objects", "60", "--seed", "1", "--json"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["agent"] == "yolov8-aot-m1"
    assert done.stderr == ""


def write_detections(path, n=300, seed=0):
    rng = np.random.default_rng(seed)
    matrix = np.array([[0.8, 0.15, 0.05], [0.2, 0.7, 0.1], [0.05, 0.25, 0.7]])
    lines = ["true,predicted"]
    for c, name in enumerate(("id", "ood", "bg")):
        lines += [f"{name},{('id', 'ood', 'bg')[k]}" for k in rng.choice(3, n, p=matrix[c])]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_run_with_a_model_written_by_from_detections(tmp_path, capsys):
    table = write_detections(tmp_path / "det.csv")
    out = tmp_path / "my-detector.toml"
    args = ["perception", "from-detections", str(table), "--out", str(out), "--bootstrap", "50"]
    assert main(args) == 0
    capsys.readouterr()
    record = run_json(capsys, str(out))
    assert record["agent"] == record["model"] == "my-detector"


def test_dirichlet_model_from_detections_runs_reproducibly(tmp_path, capsys):
    table = write_detections(tmp_path / "det.csv", n=30)
    out = tmp_path / "few.toml"
    args = ["perception", "from-detections", str(table), "--out", str(out), "--bootstrap", "0"]
    assert main([*args, "--sample", "dirichlet", "--prior", "0.5"]) == 0
    capsys.readouterr()
    model = read_model_file(out).model
    assert (model.sample, model.prior) == ("dirichlet", 0.5)
    first, again = run_json(capsys, str(out), "2"), run_json(capsys, str(out), "2")
    drop = {"wall_s", "planner_s"}
    assert {k: v for k, v in first.items() if k not in drop} == {
        k: v for k, v in again.items() if k not in drop
    }
    assert main(["perception", "show", str(out)]) == 0
    assert "each episode draws every row from Dirichlet(counts + 0.5)" in capsys.readouterr().out


def test_perception_without_an_action_prints_help_and_exits_2(capsys):
    assert main(["perception"]) == 2
    assert "from-detections" in capsys.readouterr().out


def test_list_shows_every_shipped_model_on_one_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("NAVSIM_MODELS", str(tmp_path))
    assert main(["perception", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    for name in ("oracle", "binary-t025", "binary-t075", "yolov8-aot-m0", "frcnn-aot-m1"):
        (line,) = [x for x in out if x.startswith(f"  {name} ")]
        assert "INVALID" not in line
    assert out[-1].endswith(": none")
