"""Play a schedule CSV on the car: one row per period, on absolute deadlines.

    python3 -m carlab.player s2.csv --calibration car.json --car jetracer --record p2.csv

The schedule is what `jetracer-ilc learn` or `export` writes (columns t, v, delta, ...;
s, m/s, rad; `#` lines are comments). Each row's (v, delta) becomes a steering and a
throttle command through the car's calibration (`Calibration`, a JSON file), sent at the
row's own time t after the start; the deadlines are absolute (start + t), so a late row
does not delay the next ones. The whole file is checked before the car is opened: a row
outside the car's limits stops nothing because nothing has started.

The car is stopped (throttle 0, steering at its trim) at the end of the last row's
period, on Ctrl-C or SIGTERM, when more than `max_late` rows went out later than
`late` after their deadline, and on any error. What was sent is recorded as a CSV that
`jetracer-ilc learn --schedule` reads as the played input: t (the row's scheduled time),
v and delta (the commands mapped back through the calibration), then steering, throttle,
t_sent (clock at the send, s after the start) and late (t_sent - t).

Python 3.6+ and the standard library only (the car's Jetson Nano runs JetPack's Python
3.6); the car's own package (jetracer or adafruit_servokit) is imported only by its back
end. Errors a user can cause raise PlayerError: one line on stderr, exit code 2.
"""

import argparse
import csv
import gc
import json
import math
import os
import signal
import sys
import time
from typing import NamedTuple

CALIBRATION_FORMAT = 1
RECORD_COLUMNS = ("t", "v", "delta", "steering", "throttle", "t_sent", "late")


class PlayerError(Exception):
    """A user-caused error (bad file, bad value): printed as one line, exit code 2. Its
    own type, not the rig's ilc.errors.JetracerError: the car does not have the rig."""


class Interrupted(Exception):
    """Raised by the signal handler (SIGINT, SIGTERM) to stop the car at once."""


# ---------------------------------------------------------------------------------------
# The calibration


def _number(d: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if key not in d:
        raise PlayerError(f"calibration: {where}.{key} is missing")
    x = d[key]
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not lo <= x <= hi:
        raise PlayerError(
            f"calibration: {where}.{key} must be a number in [{lo:g}, {hi:g}], got {x!r}"
        )
    return float(x)


class Calibration:
    """The map from the rig's (v m/s, delta rad) to the car's commands, both in [-1, 1]:

        steering = trim + delta / rad_per_unit                  (bicycle angle, rad)
        throttle = forward * (dead_band + v / mps_per_unit)     for v > 0; 0 for v = 0

    steering.trim: the command that drives straight; steering.rad_per_unit: bicycle angle
    per unit of command (rad; negative if the servo turns the other way);
    throttle.dead_band: the command magnitude at which the wheels start to turn;
    throttle.mps_per_unit: speed per unit of command above the dead band (m/s);
    throttle.forward: +1 or -1, the sign of a forward command;
    limits: speed_max (m/s), steering_max (rad), steering_command_max and
    throttle_command_max (|command|, <= 1): a row beyond any of them is refused.
    backend: optional settings of the car's back end (see the back ends)."""

    def __init__(self, d: dict, source: str = "calibration") -> None:
        if not isinstance(d, dict) or d.get("format") != CALIBRATION_FORMAT:
            raise PlayerError(
                f'{source}: needs "format": {CALIBRATION_FORMAT} (docs/lab_programs.md)'
            )
        known = {"format", "steering", "throttle", "limits", "backend", "source"}
        extra = sorted(set(d) - known)
        if extra:
            raise PlayerError(
                f"{source}: unknown key(s) {', '.join(extra)}; known: {', '.join(sorted(known))}"
            )
        for part in ("steering", "throttle", "limits"):
            if not isinstance(d.get(part), dict):
                raise PlayerError(f'{source}: section "{part}" (an object) is missing')
        s, th, lim = d["steering"], d["throttle"], d["limits"]
        self.trim = _number(s, "trim", "steering", -1.0, 1.0)
        self.rad_per_unit = _number(s, "rad_per_unit", "steering", -10.0, 10.0)
        if self.rad_per_unit == 0.0:
            raise PlayerError("calibration: steering.rad_per_unit must not be 0")
        self.dead_band = _number(th, "dead_band", "throttle", 0.0, 1.0)
        self.mps_per_unit = _number(th, "mps_per_unit", "throttle", 1e-6, 100.0)
        self.forward = _number(th, "forward", "throttle", -1.0, 1.0)
        if self.forward not in (-1.0, 1.0):
            raise PlayerError("calibration: throttle.forward must be 1 or -1")
        self.speed_max = _number(lim, "speed_max", "limits", 0.0, 100.0)
        self.steering_max = _number(lim, "steering_max", "limits", 0.0, math.pi / 2)
        self.steering_command_max = _number(lim, "steering_command_max", "limits", 0.0, 1.0)
        self.throttle_command_max = _number(lim, "throttle_command_max", "limits", 0.0, 1.0)
        self.backend = d.get("backend", {})
        if not isinstance(self.backend, dict):
            raise PlayerError('calibration: "backend" must be an object')
        self.source = source

    @staticmethod
    def load(path: str) -> "Calibration":
        try:
            with open(path) as fh:
                d = json.load(fh)
        except FileNotFoundError:
            raise PlayerError(f"calibration file {path} not found") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise PlayerError(f"calibration file {path} is not JSON ({exc})") from None
        return Calibration(d, str(path))

    def command(self, v: float, delta: float) -> "tuple[float, float]":
        """(steering, throttle) for speed v (m/s) and bicycle angle delta (rad)."""
        steering = self.trim + delta / self.rad_per_unit
        throttle = 0.0 if v == 0.0 else self.forward * (self.dead_band + v / self.mps_per_unit)
        return steering, throttle

    def inverse(self, steering: float, throttle: float) -> "tuple[float, float]":
        """(v, delta) that the commands stand for (the inverse of `command`)."""
        mag = self.forward * throttle
        v = 0.0 if mag <= self.dead_band else (mag - self.dead_band) * self.mps_per_unit
        return v, (steering - self.trim) * self.rad_per_unit

    def neutral(self) -> "tuple[float, float]":
        """The stop command: steering at its trim, throttle 0."""
        return self.trim, 0.0

    def refusal(self, v: float, delta: float) -> "str | None":
        """Why the row (v, delta) must not go to the car, or None."""
        if not (math.isfinite(v) and math.isfinite(delta)):
            return "v and delta must be finite numbers"
        if v < 0.0 or v > self.speed_max:
            return f"v = {v:.6g} m/s outside [0, {self.speed_max:g}] (limits.speed_max)"
        if abs(delta) > self.steering_max:
            return (
                f"|delta| = {abs(delta):.6g} rad beyond {self.steering_max:g} (limits.steering_max)"
            )
        steering, throttle = self.command(v, delta)
        if abs(steering) > self.steering_command_max:
            return (
                f"steering command {steering:.6g} beyond +-{self.steering_command_max:g} "
                "(limits.steering_command_max)"
            )
        if abs(throttle) > self.throttle_command_max:
            return (
                f"throttle command {throttle:.6g} beyond +-{self.throttle_command_max:g} "
                "(limits.throttle_command_max)"
            )
        return None


# ---------------------------------------------------------------------------------------
# The schedule, checked whole before the car moves


class Row(NamedTuple):
    line: int  # line in the file (1-based)
    t: float  # s, the row's time in the schedule
    v: float  # m/s
    delta: float  # rad
    steering: float  # command in [-1, 1]
    throttle: float  # command in [-1, 1]


class Plan(NamedTuple):
    rows: "list[Row]"
    hold: float  # s, how long the last row is held (the schedule's last period)
    source: str


def load_plan(path: str, cal: Calibration, allow_unsafe: bool = False) -> Plan:
    """Every row of the schedule at `path` read, mapped and checked against the car's
    limits; the first bad row raises PlayerError naming its line. A schedule that
    `export --allow-unsafe` marked `# UNSAFE` is refused unless allow_unsafe."""
    try:
        with open(path, newline="") as fh:
            lines = list(fh)
    except FileNotFoundError:
        raise PlayerError(f"schedule {path} not found") from None
    except UnicodeDecodeError:
        raise PlayerError(f"schedule {path} is not a UTF-8 text file") from None
    if any(ln.startswith("# UNSAFE") for ln in lines) and not allow_unsafe:
        raise PlayerError(
            f"schedule {path} is marked UNSAFE by export; not played (--allow-unsafe)"
        )
    numbered = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")]
    if not numbered:
        raise PlayerError(f"schedule {path} is empty")
    reader = csv.reader(ln for _, ln in numbered)
    header = [h.strip() for h in next(reader)]
    missing = [c for c in ("t", "v", "delta") if c not in header]
    if missing:
        raise PlayerError(
            f"schedule {path} needs columns t, v, delta; missing {', '.join(missing)}"
        )
    col = [header.index(c) for c in ("t", "v", "delta")]
    rows = []
    for i, cells in enumerate(reader):
        line = numbered[i + 1][0]
        try:
            t, v, delta = (float(cells[c]) for c in col)
        except (IndexError, ValueError):
            raise PlayerError(f"schedule {path} line {line}: t, v, delta must be numbers") from None
        if not math.isfinite(t) or (rows and t <= rows[-1].t):
            raise PlayerError(f"schedule {path} line {line}: t must be finite and increase")
        why = cal.refusal(v, delta)
        if why:
            raise PlayerError(f"schedule {path} line {line} refused, the car did not move: {why}")
        rows.append(Row(line, t, v, delta, *cal.command(v, delta)))
    if len(rows) < 2:
        raise PlayerError(f"schedule {path} needs at least two rows")
    return Plan(rows, rows[-1].t - rows[-2].t, str(path))


# ---------------------------------------------------------------------------------------
# The cars: send(steering, throttle) and close()


class FakeCar:
    """A car that records what it is sent: commands, a list of (clock s, steering,
    throttle). For tests and dry runs."""

    name = "fake"

    def __init__(self, clock=time.monotonic) -> None:
        self.clock = clock
        self.commands: list[tuple[float, float, float]] = []

    def send(self, steering: float, throttle: float) -> None:
        self.commands.append((self.clock(), steering, throttle))

    def close(self) -> None:
        pass


class JetracerCar:
    """NVIDIA's jetracer package (github.com/NVIDIA-AI-IOT/jetracer,
    jetracer/nvidia_racecar.py): NvidiaRacecar's .steering and .throttle in [-1, 1], which
    it passes on as steering * steering_gain + steering_offset and throttle *
    throttle_gain to the PCA9685 at 0x40 (steering channel 0, throttle channel 1). Its
    defaults (steering_gain -0.65, throttle_gain 0.8) would scale this player's
    calibrated commands a second time, so they are set to 1, 0 and 1 unless the
    calibration's backend section names them (steering_gain, steering_offset,
    throttle_gain)."""

    name = "jetracer"

    def __init__(self, backend: dict) -> None:
        try:
            from jetracer.nvidia_racecar import NvidiaRacecar
        except ImportError as exc:
            raise PlayerError(f"--car jetracer needs NVIDIA's jetracer package ({exc})") from None
        self.car = NvidiaRacecar()
        self.car.steering_gain = float(backend.get("steering_gain", 1.0))
        self.car.steering_offset = float(backend.get("steering_offset", 0.0))
        self.car.throttle_gain = float(backend.get("throttle_gain", 1.0))

    def send(self, steering: float, throttle: float) -> None:
        self.car.steering = steering
        self.car.throttle = throttle

    def close(self) -> None:
        pass


#: The Waveshare JetRacer's PCA9685 wiring, as NVIDIA's jetracer package drives it
#: (jetracer/nvidia_racecar.py): I2C address 0x40, steering servo on channel 0, the ESC on
#: channel 1. Pulse widths 1000-2000 us, neutral 1500 us: the RC convention (est.; not
#: from a Waveshare datasheet; adafruit_servokit's own default range is 750-2250 us).
PCA9685_DEFAULTS = {
    "address": 0x40,
    "steering_channel": 0,
    "throttle_channel": 1,
    "min_pulse_us": 1000,
    "max_pulse_us": 2000,
}


class Pca9685Car:
    """The PCA9685 board driven directly with adafruit_servokit (no jetracer package):
    each command in [-1, 1] is a continuous servo's throttle, i.e. a pulse width linear
    from min_pulse_us (-1) to max_pulse_us (+1). Settings from the calibration's backend
    section, defaults PCA9685_DEFAULTS."""

    name = "pca9685"

    def __init__(self, backend: dict) -> None:
        try:
            from adafruit_servokit import ServoKit
        except ImportError as exc:
            raise PlayerError(
                f"--car pca9685 needs adafruit-circuitpython-servokit ({exc})"
            ) from None
        cfg = dict(PCA9685_DEFAULTS)
        cfg.update({k: backend[k] for k in PCA9685_DEFAULTS if k in backend})
        kit = ServoKit(channels=16, address=int(cfg["address"]))
        self.steering = kit.continuous_servo[int(cfg["steering_channel"])]
        self.throttle = kit.continuous_servo[int(cfg["throttle_channel"])]
        for servo in (self.steering, self.throttle):
            servo.set_pulse_width_range(int(cfg["min_pulse_us"]), int(cfg["max_pulse_us"]))

    def send(self, steering: float, throttle: float) -> None:
        self.steering.throttle = steering
        self.throttle.throttle = throttle

    def close(self) -> None:
        pass


CARS = {"fake": FakeCar, "jetracer": JetracerCar, "pca9685": Pca9685Car}


def open_car(name: str, cal: Calibration):
    if name == "fake":
        return FakeCar()
    return CARS[name](cal.backend)


# ---------------------------------------------------------------------------------------
# Playing


class Sent(NamedTuple):
    t: float  # s, the row's time in the schedule (for the stop: when it was sent)
    steering: float
    throttle: float
    t_sent: float  # s after the start, clock just before the send
    late: float  # s, t_sent - t (relative to the schedule's first row)


class Result(NamedTuple):
    sent: "list[Sent]"  # every command sent, the final stop last
    reason: str  # "end", "SIGINT", "SIGTERM", "late: ...", or "error: ..."
    t0_wall: float  # time.time() at the schedule's start (t = its first row's t)
    t_signal: "float | None"  # s after the start, when the signal was caught


def play(
    plan: Plan,
    car,
    cal: Calibration,
    clock=time.monotonic,
    sleep=time.sleep,
    lead: float = 0.5,
    late: float = 0.03,
    max_late: int = 3,
    wall=time.time,
) -> Result:
    """Play `plan` on `car`: neutral first, then row j at clock t0 + (t_j - t_first),
    t0 = now + lead (s). A row sent more than `late` s after its deadline counts as
    late; the (max_late + 1)-th late row stops the car. The car is stopped on every way
    out (Interrupted, an error in send); errors other than Interrupted propagate after
    the stop."""
    sent: list[Sent] = []
    rows, first = plan.rows, plan.rows[0].t
    state = {"t_signal": None}
    reason = "end"
    t0 = clock() + lead
    t0_wall = wall() + lead

    def wait_until(deadline: float) -> None:
        while True:
            dt = deadline - clock()
            if dt <= 0.0:
                return
            sleep(dt)

    try:
        car.send(*cal.neutral())
        n_late = 0
        for row in rows:
            wait_until(t0 + (row.t - first))
            now = clock() - t0
            car.send(row.steering, row.throttle)
            sent.append(Sent(row.t, row.steering, row.throttle, now, now - (row.t - first)))
            if now - (row.t - first) > late:
                n_late += 1
                if n_late > max_late:
                    reason = f"late: {n_late} rows more than {late:g} s after their deadline"
                    break
        if reason == "end":
            wait_until(t0 + (rows[-1].t - first) + plan.hold)
    except Interrupted as exc:
        reason = str(exc)
        state["t_signal"] = getattr(exc, "at", None)
        if state["t_signal"] is not None:
            state["t_signal"] -= t0
    finally:
        now = clock() - t0
        car.send(*cal.neutral())
        end_t = rows[-1].t + plan.hold if reason == "end" else first + now
        sent.append(Sent(end_t, *cal.neutral(), now, now - (end_t - first)))
        car.close()
    return Result(sent, reason, t0_wall, state["t_signal"])


def write_record(path: str, result: Result, plan: Plan, cal: Calibration, car_name: str) -> None:
    """The record of what was sent (RECORD_COLUMNS; module docstring), written atomically.
    Its comment lines carry the start's wall-clock time (for the camera log's t = 0) and
    why the play ended."""
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as fh:
        fh.write(f"# played by carlab.player: {plan.source} on car {car_name}, ")
        fh.write(f"calibration {cal.source}\n")
        fh.write(f"# t0_unix = {result.t0_wall!r}\n")
        if result.t_signal is not None:
            fh.write(f"# signal caught at t_sent = {result.t_signal!r}\n")
        fh.write(f"# stopped: {result.reason}\n")
        w = csv.writer(fh)
        w.writerow(RECORD_COLUMNS)
        for s in result.sent:
            v, delta = cal.inverse(s.steering, s.throttle)
            w.writerow(
                [repr(float(x)) for x in (s.t, v, delta, s.steering, s.throttle, s.t_sent, s.late)]
            )
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


_caught: "list[int]" = []


def set_realtime(priority: int = 50) -> None:
    """Run this process under SCHED_FIFO at `priority` (Linux; root or CAP_SYS_NICE): a
    sleeping player then wakes on time however busy the cores are (bench/bench_player.py)."""
    if not hasattr(os, "sched_setscheduler"):
        raise PlayerError("--realtime needs Linux (sched_setscheduler)")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise PlayerError(
            "--realtime needs root or CAP_SYS_NICE: run with sudo, or without --realtime"
        ) from None


def _on_signal(signum, frame) -> None:
    # The first signal stops the play; one arriving while the car is being stopped must not
    # interrupt the stop command, so it is ignored.
    if _caught:
        return
    _caught.append(signum)
    exc = Interrupted(signal.Signals(signum).name)
    exc.at = time.monotonic()
    raise exc


def main(argv: "list[str] | None" = None) -> int:
    p = argparse.ArgumentParser(
        prog="carlab-player",
        description="Play a schedule CSV (t, v, delta) on the car on absolute deadlines and "
        "record what was sent (docs/lab_programs.md).",
    )
    p.add_argument("schedule", help="schedule CSV from `jetracer-ilc learn` or `export`")
    p.add_argument("--calibration", required=True, metavar="CAR.json", help="the car's calibration")
    p.add_argument(
        "--car", choices=sorted(CARS), default="fake", help="back end (default: fake, a dry run)"
    )
    p.add_argument("--record", required=True, metavar="PLAYED.csv", help="what was sent (new file)")
    p.add_argument(
        "--lead", type=float, default=0.5, metavar="S", help="neutral before the start, s (0.5)"
    )
    p.add_argument(
        "--late",
        type=float,
        default=0.03,
        metavar="S",
        help="a row later than this is late, s (0.03)",
    )
    p.add_argument(
        "--max-late", type=int, default=3, metavar="N", help="late rows allowed before the stop (3)"
    )
    p.add_argument(
        "--allow-unsafe", action="store_true", help="play a schedule export marked UNSAFE"
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="SCHED_FIFO scheduling (root): on time on busy cores",
    )
    args = p.parse_args(argv)
    try:
        if os.path.exists(args.record):
            raise PlayerError(f"--record {args.record} exists; give a new file name")
        folder = os.path.dirname(os.path.abspath(args.record))
        if not os.path.isdir(folder):
            raise PlayerError(f"--record {args.record}: folder {folder} does not exist")
        if not (args.lead >= 0.0 and args.late > 0.0 and args.max_late >= 0):
            raise PlayerError("--lead must be >= 0 s, --late > 0 s, --max-late >= 0")
        cal = Calibration.load(args.calibration)
        plan = load_plan(args.schedule, cal, args.allow_unsafe)
        if args.realtime:
            set_realtime()
        # Only now, with every row checked, is the car opened.
        car = open_car(args.car, cal)
    except PlayerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    print(
        f"playing {len(plan.rows)} rows ({plan.rows[-1].t - plan.rows[0].t + plan.hold:.2f} s) "
        f"on {args.car}",
        file=sys.stderr,
        flush=True,
    )
    gc.disable()  # no collection pauses while playing (the rows are allocated already)
    try:
        result = play(plan, car, cal, lead=args.lead, late=args.late, max_late=args.max_late)
    finally:
        gc.enable()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
    write_record(args.record, result, plan, cal, args.car)
    late = [s.late for s in result.sent[:-1]]
    print(
        f"stopped ({result.reason}) after {len(result.sent) - 1} rows; lateness max "
        f"{max(late, default=0.0) * 1e3:.2f} ms; record {args.record}",
        file=sys.stderr,
    )
    return 0 if result.reason == "end" else 1


if __name__ == "__main__":
    sys.exit(main())
