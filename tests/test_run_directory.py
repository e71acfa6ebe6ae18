"""A run directory is never overwritten silently, and its scenario.toml is a file a user can
edit and run again (issue 15)."""

from __future__ import annotations

import json
import tomllib

import pytest

from ilc.errors import JetracerError
from sim.run.rundir import check_out_dir, prepare_out_dir
from sim.scenario import config

FAST = ["--trials", "2", "--no-recording", "--no-figures", "--quiet"]


def test_rerun_into_an_earlier_run_is_refused_and_force_replaces_it_whole(tmp_path, cli):
    out = tmp_path / "run"
    first = cli("run", "ellipse", *FAST, "--out", str(out))
    assert first.returncode == 0, first.stderr
    (out / "schedule.csv").write_text("t,v,delta\n0,1,0\n")  # an export of the first run
    summary = (out / "summary.json").read_bytes()

    again = cli("run", "ellipse", *FAST, "--set", "plant.friction=0.5", "--out", str(out))
    assert again.returncode == 2 and again.stderr.count("\n") == 1, again.stderr
    assert "holds an earlier run; pass --force" in again.stderr
    assert (out / "summary.json").read_bytes() == summary  # untouched
    assert (out / "schedule.csv").is_file()

    forced = cli(
        "run", "ellipse", *FAST, "--set", "plant.friction=0.5", "--out", str(out), "--force"
    )
    assert forced.returncode == 0, forced.stderr
    # The stale schedule of the first run is gone: it could be played on the robot by
    # mistake as if it were this run's.
    assert not (out / "schedule.csv").exists()
    assert json.loads((out / "summary.json").read_text())["config"]["plant"]["friction"] == 0.5


def test_a_folder_that_holds_no_run_is_never_cleared(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(JetracerError, match="holds no earlier run"):
            prepare_out_dir(tmp_path, force=force)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("")
    with pytest.raises(JetracerError, match="is not a directory"):
        check_out_dir(tmp_path / "file")
    check_out_dir(tmp_path / "new")  # absent: fine, nothing created yet
    assert not (tmp_path / "new").exists()


def test_force_removes_links_without_following_them(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep")
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text("{}")
    (run / "link").symlink_to(outside, target_is_directory=True)
    prepare_out_dir(run, force=True)
    assert list(run.iterdir()) == [] and (outside / "keep.txt").read_text() == "keep"


def _scenario_toml(tmp_path, cli, *args: str) -> tuple[str, dict]:
    out = tmp_path / "run"
    proc = cli("run", *args, *FAST, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return (out / "scenario.toml").read_text(), json.loads((out / "summary.json").read_text())


def test_scenario_toml_holds_what_was_set_and_runs_again_to_the_same_run(tmp_path, cli):
    text, summary = _scenario_toml(tmp_path, cli, "ellipse_slow", "--set", "plant.friction=0.8")
    table = tomllib.loads(text)
    # What was set: the built-in's keys, the --set value and the --trials override; not
    # the derived trial-1 speed, nor an empty patches array.
    assert table == {
        "name": "ellipse_slow",
        "reference": {"kind": "ellipse", "duration": 28.0},
        "plant": {"friction": 0.8},
        "ilc": {"trials": 2},
    }
    # The resolved values are there as comments.
    assert "# v = " in text and "# [initial_input]" in text
    rerun = tmp_path / "again"
    # No --trials this time: the file carries ilc.trials = 2.
    proc = cli("run", str(tmp_path / "run" / "scenario.toml"), *FAST[2:], "--out", str(rerun))
    assert proc.returncode == 0, proc.stderr
    again = json.loads((rerun / "summary.json").read_text())
    assert again["run_id"] == summary["run_id"] and again["config"] == summary["config"]
    assert [m["rms_error"] for m in again["trials"]] == [m["rms_error"] for m in summary["trials"]]


def test_edited_scenario_toml_follows_the_edit(tmp_path):
    """Changing reference.duration changes the derived trial-1 speed v = 2 pi / T (the
    paper's v = 1 at T = 2 pi), and a [[plant.patches]] table can be appended."""
    text = config.scenario_file(config.load("ellipse_robot"))
    edited = text.replace("duration = 28.0", "duration = 20.0", 1)
    edited += (
        "\n[[plant.patches]]\nx_min = -2.4\nx_max = -1.3\ny_min = -1.4\ny_max = -0.3\n"
        "friction = 0.1\n"
    )
    path = tmp_path / "edited.toml"
    path.write_text(edited)
    s = config.load(str(path))
    assert s.reference.duration == 20.0
    assert s.initial_input.v == pytest.approx(2 * 3.141592653589793 / 20.0, rel=1e-15)
    assert len(s.plant.patches) == 1 and s.plant.patches[0].friction == 0.1
