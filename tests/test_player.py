"""The car's schedule player (carlab/player.py, docs/lab_programs.md): the calibration's
map, absolute deadlines (no drift) and the late-row budget on an injected clock, a bad row
refused before the car is opened, the stop on SIGINT in real time, and the record read
back by the rig's own readers (sim.run.schedule.load_schedule, `learn --schedule`)."""

from __future__ import annotations

import ast
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from carlab import player
from carlab.player import Calibration, FakeCar, PlayerError, load_plan, play

REPO = Path(__file__).resolve().parent.parent

CAL = {
    "format": 1,
    "steering": {"trim": 0.05, "rad_per_unit": -0.5},
    "throttle": {"dead_band": 0.1, "mps_per_unit": 2.0, "forward": 1},
    "limits": {
        "speed_max": 1.0,
        "steering_max": 0.45,
        "steering_command_max": 1.0,
        "throttle_command_max": 0.7,
    },
}


def write_cal(tmp_path: Path, d: dict = CAL) -> Path:
    p = tmp_path / "car.json"
    p.write_text(json.dumps(d))
    return p


def write_schedule(path: Path, n: int, period: float = 0.06, v=0.4, delta=0.1) -> Path:
    with path.open("w") as fh:
        fh.write("t,v,delta,delta_left,delta_right,wheel_speed\n")
        for j in range(n):
            vj = v(j) if callable(v) else v
            fh.write(f"{j * period!r},{vj!r},{delta!r},0,0,0\n")
    return path


class FakeClock:
    """Time that moves only when the player sleeps: each sleep(dt) lasts dt plus the
    overshoot(now) it is given (a scheduler waking the process late)."""

    def __init__(self, overshoot=lambda now: 0.0) -> None:
        self.now = 1000.0
        self.overshoot = overshoot

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += dt + self.overshoot(self.now)


def test_calibration_map_by_hand():
    cal = Calibration(CAL)
    # steering = trim + delta / rad_per_unit = 0.05 + 0.1 / -0.5 = -0.15
    # throttle = dead_band + v / mps_per_unit = 0.1 + 0.4 / 2 = 0.3
    s, th = cal.command(0.4, 0.1)
    assert s == pytest.approx(-0.15, abs=1e-15)
    assert th == pytest.approx(0.3, abs=1e-15)
    assert cal.inverse(s, th) == pytest.approx((0.4, 0.1), abs=1e-15)
    assert cal.command(0.0, 0.0) == (0.05, 0.0)  # v = 0: no throttle at all, not the dead band
    assert cal.neutral() == (0.05, 0.0)
    # v = 1.0 m/s is within speed_max but needs throttle 0.1 + 0.5 = 0.6 <= 0.7: allowed
    assert cal.refusal(1.0, 0.0) is None
    assert "speed_max" in cal.refusal(1.01, 0.0)
    assert "steering_max" in cal.refusal(0.4, -0.46)
    assert "finite" in cal.refusal(math.nan, 0.0)


def test_calibration_file_errors(tmp_path):
    bad = dict(CAL, extra=1)
    with pytest.raises(PlayerError, match="unknown key"):
        Calibration(bad)
    with pytest.raises(PlayerError, match="throttle.dead_band"):
        Calibration(dict(CAL, throttle={"mps_per_unit": 2.0, "forward": 1}))
    with pytest.raises(PlayerError, match="format"):
        Calibration(dict(CAL, format=2))
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(PlayerError, match="not JSON"):
        Calibration.load(str(tmp_path / "x.json"))


def test_absolute_deadlines_do_not_drift(tmp_path):
    # Every sleep wakes 4 ms late. With deadlines start + t_j, each row is 4 ms late and no
    # more; sleeping one period per row (relative deadlines) would leave row 466 of a 28 s
    # schedule 466 * 4 ms = 1.9 s late.
    cal = Calibration(CAL)
    plan = load_plan(str(write_schedule(tmp_path / "s.csv", 467)), cal)
    clock = FakeClock(lambda now: 0.004)
    car = FakeCar(clock)
    res = play(plan, car, cal, clock=clock, sleep=clock.sleep, lead=0.5, late=0.03, max_late=3)
    assert res.reason == "end"
    late = np.array([s.late for s in res.sent[:-1]])
    assert len(late) == 467
    np.testing.assert_allclose(late, 0.004, atol=1e-9)
    # the car: neutral, the 467 rows, the stop; the stop one period after the last row
    assert len(car.commands) == 469
    assert car.commands[0][1:] == car.commands[-1][1:] == cal.neutral()
    t0 = car.commands[1][0] - 0.004
    assert car.commands[-1][0] - t0 == pytest.approx(466 * 0.06 + 0.06 + 0.004, abs=1e-9)


def test_late_rows_stop_the_car_after_the_budget(tmp_path):
    # From clock 1002.0 on (row ~25), every wake-up is 50 ms late (> late = 30 ms): rows
    # 1..3 late are tolerated, the 4th late row is the last sent, then the stop.
    cal = Calibration(CAL)
    plan = load_plan(str(write_schedule(tmp_path / "s.csv", 100)), cal)
    clock = FakeClock(lambda now: 0.05 if now > 1002.0 else 0.0)
    car = FakeCar(clock)
    res = play(plan, car, cal, clock=clock, sleep=clock.sleep, late=0.03, max_late=3)
    assert res.reason.startswith("late: 4 rows")
    late = [s.late for s in res.sent[:-1]]
    assert sum(x > 0.03 for x in late) == 4 and late[-1] > 0.03
    assert car.commands[-1][1:] == cal.neutral()
    assert len(res.sent) - 1 < 100


def test_interrupt_stops_the_car_on_the_spot(tmp_path):
    cal = Calibration(CAL)
    plan = load_plan(str(write_schedule(tmp_path / "s.csv", 100)), cal)
    clock = FakeClock()

    class Car(FakeCar):
        def send(self, steering, throttle):
            super().send(steering, throttle)
            if len(self.commands) == 11:  # neutral + 10 rows
                raise player.Interrupted("SIGINT")

    car = Car(clock)
    res = play(plan, car, cal, clock=clock, sleep=clock.sleep)
    assert res.reason == "SIGINT"
    assert len(car.commands) == 12 and car.commands[-1][1:] == cal.neutral()
    # no time passed between the interrupted send and the stop
    assert car.commands[-1][0] == car.commands[-2][0]


def test_bad_row_is_refused_before_the_car_is_opened(tmp_path, capsys):
    # Row 51 (line 52) asks 1.2 m/s, beyond limits.speed_max = 1.0. --car jetracer is not
    # installed here: reaching it would be a different error, so the refusal comes from
    # checking the whole file before the car is opened.
    sched = write_schedule(tmp_path / "s.csv", 100, v=lambda j: 1.2 if j == 50 else 0.4)
    rec = tmp_path / "played.csv"
    rc = player.main(
        [str(sched), "--calibration", str(write_cal(tmp_path)), "--car", "jetracer",
         "--record", str(rec)]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "line 52 refused" in err and "speed_max" in err
    assert not rec.exists()
    # the same file, good: now the car is opened, and its missing package is the error
    sched = write_schedule(tmp_path / "s.csv", 100)
    rc = player.main(
        [str(sched), "--calibration", str(write_cal(tmp_path)), "--car", "jetracer",
         "--record", str(rec)]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "jetracer package" in err and not rec.exists()


def test_unsafe_export_is_refused(tmp_path):
    p = tmp_path / "s.csv"
    write_schedule(p, 10)
    p.write_text("# UNSAFE (--allow-unsafe): speed\n" + p.read_text())
    with pytest.raises(PlayerError, match="UNSAFE"):
        load_plan(str(p), Calibration(CAL))
    assert len(load_plan(str(p), Calibration(CAL), allow_unsafe=True).rows) == 10


def test_sigint_stops_within_one_period(tmp_path):
    # Real time, 2 s of a 6 s schedule: SIGINT to the player's process; the record says
    # when the handler caught it and when the stop was sent (the player's own clock).
    sched = write_schedule(tmp_path / "s.csv", 100)
    rec = tmp_path / "played.csv"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "carlab.player", str(sched), "--calibration",
         str(write_cal(tmp_path)), "--record", str(rec), "--lead", "0"],
        stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.stderr.readline().startswith("playing 100 rows")
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    assert proc.wait(timeout=30) == 1, rest
    lines = rec.read_text().splitlines()
    assert "# stopped: SIGINT" in lines
    t_signal = float(next(ln for ln in lines if ln.startswith("# signal")).split("=")[1])
    rows = [ln.split(",") for ln in lines if not ln.startswith("#")][1:]
    stop = rows[-1]
    assert (float(stop[3]), float(stop[4])) == Calibration(CAL).neutral()
    assert 0.0 <= float(stop[5]) - t_signal < 0.06  # the stop within one 60 ms period
    assert 10 < len(rows) - 1 < 40  # ~1 s of rows was played, not the whole schedule


def test_record_is_the_played_input_for_learn(tmp_path):
    # The record of a complete play reads back with the rig's own readers as the schedule
    # that was played, and `learn` learns the same next schedule from it as from the
    # schedule itself.
    from sim.lab.robot_loop import learn_scenario, write_log
    from sim.run.schedule import load_schedule
    from sim.scenario import config

    scen = config.load("ellipse_robot", {})
    learn_scenario(scen, tmp_path / "s1.csv")
    cal = Calibration(dict(CAL, limits=dict(CAL["limits"], steering_max=0.53, speed_max=1.5,
                                            throttle_command_max=1.0)))  # fmt: skip
    plan = load_plan(str(tmp_path / "s1.csv"), cal)
    clock = FakeClock()
    res = play(plan, FakeCar(clock), cal, clock=clock, sleep=clock.sleep)
    rec = tmp_path / "played.csv"
    player.write_record(str(rec), res, plan, cal, "fake")

    s1, played = load_schedule(tmp_path / "s1.csv"), load_schedule(rec)
    n = len(s1.time)
    assert len(played.time) == n + 1  # the rows, then the stop one period after the last
    np.testing.assert_array_equal(played.time[:n], s1.time)
    # the commands mapped back through the calibration: the schedule to rounding
    np.testing.assert_allclose(played.v[:n], s1.v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(played.delta[:n], s1.delta, rtol=0, atol=1e-15)
    assert played.v[n] == 0.0

    # a log of the trial (here the reference itself shifted by 5 cm), learned from twice
    from sim.scenario.references import build_reference, time_grid

    ref = build_reference(scen.reference)
    samples = ref.sample(time_grid(ref.duration, scen.plant.control_period))
    log = write_log(tmp_path / "log1.csv", samples.time, samples.state + [0.05, 0.0, 0.0])
    a = learn_scenario(scen, tmp_path / "a.csv", trial_log=log, played=tmp_path / "s1.csv",
                       state_path=tmp_path / "a.npz")  # fmt: skip
    b = learn_scenario(scen, tmp_path / "b.csv", trial_log=log, played=rec,
                       state_path=tmp_path / "b.npz")  # fmt: skip
    assert a.metrics == b.metrics
    sa, sb = load_schedule(tmp_path / "a.csv"), load_schedule(tmp_path / "b.csv")
    np.testing.assert_allclose(sb.v, sa.v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sb.delta, sa.delta, rtol=0, atol=1e-12)


def test_player_is_python36_and_standard_library_only():
    # The car's Jetson Nano has Python 3.6 and not the rig: the player must parse as 3.6
    # and import, at module level, the standard library only (the back ends' packages are
    # imported inside their classes).
    src = (REPO / "carlab" / "player.py").read_text()
    tree = ast.parse(src, feature_version=(3, 6))
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            top.add(node.module.split(".")[0])
    assert top <= sys.stdlib_module_names, top - sys.stdlib_module_names
    assert "from __future__" not in src and "dataclass" not in src
    lazy = {
        n.module.split(".")[0] if isinstance(n, ast.ImportFrom) else n.names[0].name
        for n in ast.walk(tree)
        if isinstance(n, ast.Import | ast.ImportFrom) and n not in tree.body
    }
    assert lazy == {"jetracer", "adafruit_servokit"}
