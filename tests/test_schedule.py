"""The paper's Sec. 6 protocol: export a learned schedule, replay it open loop; compare runs.

Issue 6 items 1, 6, 7.
"""

import json

import numpy as np
import pytest
from conftest import run_cli, run_scenario

from ilc.errors import JetracerError
from sim.run.runner import prepare
from sim.run.schedule import load_schedule, replay
from sim.scenario import config


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "ellipse_slow"
    r = run_cli(
        "run",
        "ellipse_slow",
        "--plant",
        "mujoco",
        "--trials",
        "3",
        "--out",
        str(out),
        "--no-recording",
        "--no-figures",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.parametrize("period", [0.06, 0.02])
def test_exported_csv_replays_to_the_last_trial(mujoco_run, tmp_path, period):
    # Exported at the run's own 60 ms period or finer (0.02 s = a hold of the same samples),
    # the schedule holds exactly the inputs the car received: interpolation error is 0 and
    # the open-loop replay on a fresh plant reproduces the closed-loop trial up to the
    # 17-digit CSV round trip and delta -> omega -> delta (eq. 24-25), ~1e-15 rad, which the
    # dynamics amplify to well under 1e-9 m over 28 s.
    csv = tmp_path / "s.csv"
    r = run_cli("export", str(mujoco_run), "--period", str(period), "--out", str(csv))
    assert r.returncode == 0, r.stderr
    header = csv.read_text().splitlines()[0]
    assert header == "t,v,delta,delta_left,delta_right,wheel_speed"
    sched = load_schedule(csv)
    assert np.allclose(np.diff(sched.time), period)
    prep = prepare(config.load(str(mujoco_run / "scenario.toml")))
    trial = replay(prep.plant, sched, prep.samples.time, prep.samples.state, prep.vehicle.wheelbase)
    last = np.load(mujoco_run / "trials.npz")["state"][-1]
    np.testing.assert_allclose(trial.state, last, atol=1e-9)


def test_export_bad_input(tmp_path, mujoco_run):
    r = run_cli("export", str(tmp_path))
    assert r.returncode == 2 and "not a run directory" in r.stderr
    r = run_cli("export", str(mujoco_run), "--period", "-1", "--out", str(tmp_path / "x.csv"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()
    with pytest.raises(JetracerError, match="needs numeric columns"):
        (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
        load_schedule(tmp_path / "bad.csv")


def test_compare_table_and_figure(mujoco_run, tmp_path):
    r = run_cli(
        "compare", str(mujoco_run), str(mujoco_run), "--labels", "a,b", "--out", str(tmp_path)
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("| run | plant") and len(lines) == 4
    assert lines[2].startswith("| a | mujoco") and lines[3].startswith("| b | mujoco")
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    rows = json.loads((tmp_path / "compare.json").read_text())
    s = json.loads((mujoco_run / "summary.json").read_text())
    assert rows[0]["rms_error"] == [t["rms_error"] for t in s["trials"]]
    r = run_cli("compare", str(mujoco_run), "--labels", "a,b")
    assert r.returncode == 2


def test_both_protocols_side_by_side(tmp_path):
    # in_loop trials on MuJoCo, and the replay protocol: the kinematic learner's schedule of
    # every trial played open loop on MuJoCo. Trial 1 is the same open-loop input u_1 in
    # both, so its error must agree exactly; afterwards they differ.
    out = tmp_path / "both"
    r = run_cli(
        "run",
        "ellipse_slow",
        "--plant",
        "mujoco",
        "--trials",
        "3",
        "--set",
        "protocol.kind=both",
        "--out",
        str(out),
        "--no-recording",
        "--no-figures",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["protocol"] == "both" and len(s["replay"]["trials"]) == 3
    rep, loop = s["replay"]["trials"], s["trials"]
    assert rep[0]["rms_error"] == pytest.approx(loop[0]["rms_error"], rel=1e-12)
    # The replay's learner is the kinematic model at the robot's period with the car's
    # limits (sim/run/build.py learner): its trial 1 (u_1, no gains yet) is that plant's run of
    # the scenario, to rounding. Its learned trials, deterministic fixed-step arcs, pinned
    # to 1e-8 (tests/test_laws.py NOISE): 0.34177 and 0.069706 m at trials 2 and 3.
    _, kin = run_scenario(
        "ellipse_slow",
        {
            "ilc.trials": 1,
            "plant.kind": "kinematic",
            "plant.control_period": 0.06,
            "plant.integrator": "fixed",
            "plant.limits": True,
        },
    )
    learned = [t["learning_rms_position_error"] for t in rep]
    assert learned[0] == pytest.approx(kin.metrics[0]["rms_position_error"], rel=1e-12)
    np.testing.assert_allclose(learned[1:], [0.3417656807068043, 0.06970582170985794], rtol=1e-8)
    # On MuJoCo the two protocols part after trial 1: in the loop the law learns from the
    # car (0.354, 0.120 measured), replayed the kinematic schedule meets the car's lag and
    # slip open loop (0.498, 0.406): the paper's Sec. 6 gap. MuJoCo runs are deterministic;
    # 1e-3 is the digits quoted, and the two differ by 40 % and more.
    np.testing.assert_allclose(
        [t["rms_error"] for t in loop],
        [1.246318234545085, 0.3539795061808513, 0.11959845740811388],
        rtol=1e-3,
    )
    np.testing.assert_allclose(
        [t["rms_error"] for t in rep],
        [1.246318234545085, 0.49843511245161093, 0.4063059389142753],
        rtol=1e-3,
    )
    assert np.load(out / "replay_trials.npz")["state"].shape[0] == 3


def test_replay_protocol_needs_mujoco():
    with pytest.raises(JetracerError, match="replays on the mujoco or diffdrive plant"):
        config.load("ellipse", {"protocol.kind": "replay"})
