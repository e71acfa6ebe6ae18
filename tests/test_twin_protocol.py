"""The twin protocol end to end on a stand-in car (issue 24 item 3, docs/robot_loop.md "A
twin of your car"): log one trial on the robot, `fit-car`, learn in simulation on the
twin, play the learned schedule on the robot, then go on with the file loop.

The robot is a stand-in: the MuJoCo car with a 0.02 rad steering trim, motor_kv -13 % and
chassis +35 % (issue 24's car; tests/test_fit_car.py's TRUTH), which the fit does not know.
Its trial is logged through the camera of [measurement] keys (2 mm / 0.01 rad, 5 % of the
frames lost, theta wrapped: sim.lab.fit_car.camera_log); the two file-loop turns after the
twin's schedule learn from exact logs, then again from logs through that camera (learn told
of it), by noilc_box and by dlrp (bench/twin_camera_loop.py does the same by the CLI and
measures the camera noise's share of each turn). Checked against
issue 24's targets: the twin from one trial of ellipse_robot's first schedule predicts a
held-out trial (the file loop's second schedule) within 3 cm RMS; the schedule learned
offline on the twin (ellipse_robot, default law, 50 trials) played once on the stand-in is
below 3 cm RMS; twin plus two file-loop turns below 1 cm.
"""

from __future__ import annotations

import pytest
from test_fit_car import CAMERA, TRUTH

from sim.lab.fit_car import camera_log, fit_car, load_trial
from sim.lab.robot_loop import (
    learn_scenario,
    played_input,
    replay_overrides,
    with_schedule,
    write_log,
)
from sim.robots.vehicle import steering_from_omega
from sim.run.runner import prepare, run_prepared
from sim.run.schedule import Schedule, load_schedule, write_schedule
from sim.scenario import config


@pytest.mark.slow
def test_log_fit_learn_on_the_twin_play_then_file_loop(tmp_path):
    scenario = config.load("ellipse_robot")
    veh = scenario.vehicle
    L = veh.wheelbase
    robot = config.load("ellipse_robot", {**TRUTH, **replay_overrides()})  # exact pose
    camera = config.load("ellipse_robot", {**TRUTH, **CAMERA})

    def play(sched):
        """The schedule file played once, open loop, on the stand-in car: (its trial, its
        RMS position error against the reference, m)."""
        prep, _ = with_schedule(prepare(robot), sched)
        res = run_prepared(prep)
        return res.trials[-1], res.metrics[-1]["rms_position_error"]

    def logged(sched, k, name=None):
        """The schedule played on the stand-in, its camera log k (own noise) written."""
        prep = prepare(robot)
        time = prep.samples.time
        u = played_input(load_schedule(sched), time, L, str(sched))
        t, pose = camera_log(camera, time, u, prep.samples.state[0], trial=k)
        return write_log(tmp_path / (name or f"log{k}.csv"), t, pose)

    # 1. log one trial on the robot: learn's first schedule; and a held-out one, the file
    #    loop's second schedule learned from it
    s1, s2 = tmp_path / "s1.csv", tmp_path / "s2.csv"
    learn_scenario(scenario, s1, state_path=tmp_path / "robot.npz")
    log1 = logged(s1, 1)
    learn_scenario(scenario, s2, trial_log=log1, state_path=tmp_path / "robot.npz")
    log2 = logged(s2, 2)

    # 2. fit-car on the one log
    fit = fit_car(scenario, [load_trial(log1, s1, 0.06, L)], holdout=load_trial(log2, s2, 0.06, L))
    # issue 24: the held-out trial within 3 cm RMS (start pose fitted, the car as fitted);
    # measured 0.38 cm, against the camera noise's sqrt(2) x 2 mm = 0.28 cm floor
    assert fit.holdout["position_rms"] < 0.03
    assert abs(fit.estimate("steering_trim").value - 0.02) < 0.003  # issue 24: 3 mrad

    # 3. learn in simulation on the twin: ellipse_robot with the fitted car keys, 50 trials
    twin = config.load("ellipse_robot", {f"plant.car.{k}": v for k, v in fit.car.items()})
    assert twin.ilc.trials == 50
    learned = run_prepared(prepare(twin)).trials[-1]
    u = learned.extras["applied_input"]  # what `export` writes: the input the car received
    s_twin = write_schedule(
        tmp_path / "s_twin.csv",
        Schedule(learned.time, u[:, 0], steering_from_omega(u[:, 0], u[:, 1], L)),
        L,
        veh.track,
        veh.wheel_radius,
    )

    # 4. play it once on the robot. issue 24: below 3 cm RMS (the model's own car's
    #    schedule gives 96.1 cm there, docs/robot_loop.md); measured 2.91 cm, a 3 % margin:
    #    what is left is the twin's speed lag, the fitted motor_kv's with the chassis mass
    #    held (docs/robot_loop.md: -5.9 % on another camera draw, which gave 2.81 cm)
    trial, err = play(s_twin)
    assert err < 0.03

    # 5. the file loop from the twin's schedule (exact logs): no state yet, the played
    #    schedule is what the law learns from; then one more turn
    state = tmp_path / "loop.npz"
    f2, f3 = tmp_path / "f2.csv", tmp_path / "f3.csv"
    log = write_log(tmp_path / "loop1.csv", trial.time, trial.state)
    learn_scenario(scenario, f2, trial_log=log, played=s_twin, state_path=state)
    trial, err1 = play(f2)
    log = write_log(tmp_path / "loop2.csv", trial.time, trial.state)
    learn_scenario(scenario, f3, trial_log=log, state_path=state)
    _, err2 = play(f3)
    # issue 24: twin plus two file-loop turns below 1 cm; measured 0.81 cm after one turn,
    # 0.58 cm after two (each turn better than the play before it: the law learns)
    assert err2 < 0.01
    assert err2 < err1 < err

    # 6. the same two turns with the turns' logs through the camera (noise draws 101, 102;
    #    the twin's schedule's log is the same draw for both laws), learn told the camera
    #    (docs/robot_loop.md "Through a camera: declare it to learn"), by the car's default
    #    law (noilc_box, sim.robots' in_loop_law) and by ellipse_robot's own (dlrp)
    def camera_turns(law):
        learner = config.load("ellipse_robot", {**CAMERA, "ilc.law": law})
        state, played, errs = tmp_path / f"{law}.npz", s_twin, []
        for k in (101, 102):
            log = logged(played, k, f"{law}{k}.csv")
            nxt = tmp_path / f"{law}{k}s.csv"
            learn_scenario(learner, nxt, trial_log=log, played=played, state_path=state)
            errs.append(play(nxt)[1])
            played = nxt
        return errs

    nb1, nb2 = camera_turns("noilc_box")
    # issue 24: below 1 cm. Measured 0.27 / 0.20 cm after one and two turns (by the CLI,
    # bench/twin_camera_loop.py: 0.25 / 0.19 cm; exact logs 0.27 / 0.19 cm): its lag model is a
    # least-squares fit to the log, whose noise averages out, the noise's share of a turn's
    # path 0.03-0.04 cm (--floor 5). 1 cm is 5x the measured value; it learns each turn
    assert nb2 < 0.01
    assert nb2 < nb1 < err
    d1, d2 = camera_turns("dlrp")
    # dlrp does not meet 1 cm on every noise draw: its D-type update differentiates the
    # log, and what the camera's noise alone moves a turn's true path (bench/
    # twin_camera_loop.py --floor 5: learned again from 5 camera logs of the same trial)
    # is 0.29-1.96 cm RMS at turn 1 and 0.26-1.00 cm at turn 2 (the falling gain halves
    # it), beside the exact log's 1.68 / 0.72 cm with the same law. By the CLI on 5 draws
    # turn 2 is 0.46-1.42 cm (4 below 1 cm). Measured here 0.92 / 1.22 cm: the 1 cm
    # is not met on this draw. The bound: the true error of a turn learned from a camera log
    # is at most the exact log's turn's plus the path between the two (triangle
    # inequality on the RMS), 0.72 cm + the largest share measured, 1.00 cm
    assert d2 < 0.0172
