"""The inputs and faults of issue 28 that still escaped, for every command but `learn`: each
ends with one line on stderr (what is wrong, how to fix it), exit code 2 (1 for a fault of
the machine, docs/reliability.md), no traceback, nothing written and no input overwritten.

- replay: a schedule row outside the car's limits refused (or clipped with --clip, and said
  how much); the floor friction of the trial it replays (--trial K)
- compare of a run with no trials, compare/run --out where nothing can be written, run
  --connect to a viewer that is not there, view --web --port outside 1..65535
- Ctrl-C while the command line imports; an interrupt Python re-raised wrapped
- every process the command starts (the recording's writer, the web viewer) ends with it,
  whatever signal ends it (SIGTERM, SIGINT to its PID alone, kill -9)
- real faults, not monkeypatched: a file-size limit (RLIMIT_FSIZE) for a full disk, and an
  output folder made read-only mid-run for a process without root's override of file modes
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ilc.errors import JetracerError
from scenarios import cli
from scenarios.guard import run_guarded
from sim.run.rundir import load_summary, load_trials
from sim.scenario import config

REPO = Path(__file__).resolve().parent.parent
LINUX = sys.platform.startswith("linux")
# a small run: the paper's ellipse on the fixed-step kinematic plant, 0.05 s periods
SMALL = ["--set", "plant.integrator='fixed'", "--set", "plant.control_period=0.05"]
QUIET = ["--no-figures", "--no-recording"]


def _refused(capsys, argv: list[str], *words: str) -> str:
    """The command refuses argv: exit 2, one line on stderr naming `words`, nothing on
    stdout."""
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error: "), err
    for w in words:
        assert w in err, (w, err)
    assert out == "", out
    return err


def _grid(scenario: str, overrides: dict) -> np.ndarray:
    """The control grid (s) of a scenario's trial: reference.duration (+ run-up) at the
    control period."""
    s = config.load(scenario, overrides)
    dt = s.plant.control_period
    return np.arange(0.0, s.reference.duration + s.reference.run_up + dt / 2, dt)


def _schedule(path: Path, t: np.ndarray, v: float = 0.3, delta: float = 0.1, **rows) -> Path:
    """A schedule CSV (t, v, delta) of constant v and delta on the grid t; rows={"v5": 50}
    sets data row 5's v (1-based, the header not counted)."""
    vs, ds = np.full(len(t), v), np.full(len(t), delta)
    for key, value in rows.items():
        (vs if key[0] == "v" else ds)[int(key[1:]) - 1] = value
    lines = ["t,v,delta"] + [
        f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, vs, ds, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------------------
# 1. replay: rows outside the car's limits


KINEMATIC = ["--scenario", "ellipse", "--plant", "kinematic", *SMALL, *QUIET]


@pytest.mark.parametrize(
    ("row", "words"),
    [
        # the car's limits: vehicle.speed_max 2.5 m/s, no reversing (v_min = 0),
        # vehicle.steering_limit_deg 30 deg (sim/robots/vehicle.py, the JetRacer's)
        ({"v5": 50.0}, ["row 5 (t = 0.2 s)", "v = 50 m/s", "vehicle.speed_max 2.5 m/s"]),
        ({"v5": -1.0}, ["row 5 (t = 0.2 s)", "v = -1 m/s", "below 0 m/s"]),
        # 2 rad = 114.6 deg
        ({"d5": 2.0}, ["row 5 (t = 0.2 s)", "delta = 2 rad (114.6 deg)", "30 deg"]),
    ],
    ids=["50 m/s", "-1 m/s", "2 rad"],
)
def test_replay_refuses_a_row_outside_the_limits(tmp_path, capsys, row, words):
    t = _grid("ellipse", {"plant.control_period": 0.05})
    csv = _schedule(tmp_path / "s.csv", t, **row)
    before = csv.read_bytes()
    out = tmp_path / "replay"
    _refused(capsys, ["replay", str(csv), *KINEMATIC, "--out", str(out)], *words, "--clip")
    assert not out.exists() and csv.read_bytes() == before


def test_replay_clip_clips_and_says_how_much(tmp_path, capsys):
    t = _grid("ellipse", {"plant.control_period": 0.05})
    csv = _schedule(tmp_path / "s.csv", t, v=0.3, delta=0.1, v3=50.0, d7=-2.0)
    out = tmp_path / "replay"
    assert cli.main(["replay", str(csv), *KINEMATIC, "--clip", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    # by hand: 50 - 2.5 = 47.5 m/s; 2 rad - 30 deg = 114.5916 - 30 = 84.59 deg
    assert (
        f"replay: clipped 2 of {len(t)} rows of {csv} to the car's limits (speed by up to "
        "47.5 m/s, steering by up to 84.59 deg)"
    ) in err, err
    clipped = load_summary(out)["replay_clipped"]
    assert clipped["rows"] == 2 and clipped["max_speed_excess"] == 47.5
    np.testing.assert_allclose(clipped["max_steering_excess_deg"], np.rad2deg(2) - 30, rtol=1e-12)
    u = load_trials(out)["input"][0]  # what the car was given: [v, omega] per period
    assert u[2, 0] == 2.5  # row 3 played at the top speed
    L = config.load("ellipse").vehicle.wheelbase
    # row 7 at the steering limit, omega = v tan(delta) / L (eq. 24)
    np.testing.assert_allclose(u[6, 1], 0.3 * np.tan(-np.deg2rad(30.0)) / L, rtol=1e-12)
    np.testing.assert_allclose(u[0], [0.3, 0.3 * np.tan(0.1) / L], rtol=1e-12)  # untouched


# ---------------------------------------------------------------------------------------
# 2. replay: the friction of the trial it replays

# a short ellipse on the MuJoCo car (8 s, the robot's 60 ms loop): cheap to replay
SHORT = {"reference.duration": 8.0}


def _replay_mujoco(tmp_path, name: str, csv: Path, *extra: str) -> dict:
    out = tmp_path / name
    sets = [x for k, v in SHORT.items() for x in ("--set", f"{k}={v}")]
    argv = ["replay", str(csv), "--scenario", "ellipse_robot", *sets, *QUIET, *extra]
    assert cli.main([*argv, "--out", str(out)]) == 0
    return {"summary": load_summary(out), "state": load_trials(out)["state"][0]}


@pytest.mark.slow
def test_replay_plays_the_friction_of_the_trial_it_replays(tmp_path, capsys):
    t = _grid("ellipse_robot", SHORT)
    csv = _schedule(tmp_path / "s.csv", t, v=0.4, delta=0.3)
    # trial 2 of friction_per_trial [1.0, 0.02] is the floor of mu 0.02, on which the
    # reference check (at the trial's friction) finds the ellipse infeasible: it is played
    # anyway (allow_infeasible), to see the car slide
    ice_ok = ("--set", "allow_infeasible=true")
    two = _replay_mujoco(tmp_path, "t2", csv, "--trial", "2", "--set",
                         "plant.friction_per_trial=[1.0, 0.02]", *ice_ok)  # fmt: skip
    ice = _replay_mujoco(tmp_path, "ice", csv, "--set", "plant.friction_per_trial=[0.02]",
                         *ice_ok)  # fmt: skip
    one = _replay_mujoco(tmp_path, "t1", csv, "--set", "plant.friction_per_trial=[1.0, 0.02]")
    np.testing.assert_array_equal(two["state"], ice["state"])  # the same floor, bit for bit
    # and not trial 1's: the turn needs v^2 tan(delta) / L = 0.16 * 0.309 / 0.15 = 0.33
    # m/s^2 of grip, more than mu g = 0.2 m/s^2 on mu 0.02 (it slides) and far less than on
    # mu 1.0 (it grips): the paths part (measured 0.78 m at most)
    assert np.max(np.abs(two["state"][:, :2] - one["state"][:, :2])) > 0.1
    assert two["summary"]["config"]["plant"]["friction_per_trial"] == [0.02]
    assert two["summary"]["replayed_trial"] == 2
    # plant.friction_random: trial K's draw is the K-th of U(low, high) from numpy's
    # default_rng(seed), one per trial in trial order (docs/scenarios: friction_random)
    seed = config.load("ellipse_robot").seed
    drawn = np.random.default_rng(seed).uniform(0.3, 0.9, 3)[2]
    three = _replay_mujoco(tmp_path, "r3", csv, "--trial", "3", "--set",
                           "plant.friction_random=[0.3, 0.9]")  # fmt: skip
    assert three["summary"]["config"]["plant"]["friction_per_trial"] == [drawn]
    assert f"(floor mu {drawn:.4g}, trial 3's)" in capsys.readouterr().out


def test_replay_trial_out_of_range(tmp_path, capsys):
    csv = _schedule(tmp_path / "s.csv", _grid("ellipse", {}))
    out = tmp_path / "r"
    _refused(capsys, ["replay", str(csv), *KINEMATIC, "--trial", "0", "--out", str(out)],
             "--trial must lie in 1..10000")  # fmt: skip
    assert not out.exists()


def test_replay_refuses_a_schedule_inside_the_folder_it_empties(tmp_path, capsys):
    out = tmp_path / "r"
    t = _grid("ellipse", {"plant.control_period": 0.05})
    assert cli.main(["replay", str(_schedule(tmp_path / "s.csv", t)), *KINEMATIC, "--out",
                     str(out)]) == 0  # fmt: skip
    csv = _schedule(out / "s.csv", t)  # a schedule kept in the run's folder
    before = csv.read_bytes()
    capsys.readouterr()
    _refused(capsys, ["replay", str(csv), *KINEMATIC, "--out", str(out), "--force"],
             "lies inside the output directory")  # fmt: skip
    assert csv.read_bytes() == before and (out / "summary.json").is_file()


# ---------------------------------------------------------------------------------------
# 3. and 4. compare, run, view, export: refused before anything is written or printed


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A small finished kinematic run (2 trials, no recording)."""
    out = tmp_path_factory.mktemp("hostile") / "ok"
    argv = ["run", "ellipse", "--trials", "2", "--quiet", *SMALL, *QUIET, "--out", str(out)]
    assert cli.main(argv) == 0
    return out


def _copy(run: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(run, dest)
    return dest


def test_compare_of_a_run_without_trials(run_dir, tmp_path, capsys):
    d = _copy(run_dir, tmp_path / "empty")
    s = json.loads((d / "summary.json").read_text())
    s.update(trials=[], status="interrupted")  # stopped before trial 1 finished
    (d / "summary.json").write_text(json.dumps(s))
    _refused(capsys, ["compare", str(run_dir), str(d)], "has no finished trial", "leave it out")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_out_where_nothing_can_be_written(run_dir, tmp_path, capsys):
    # /proc passes os.access(W_OK) for root, but no folder can be made in it
    _refused(capsys, ["compare", str(run_dir), "--out", "/proc/x"], "--out /proc/x", "writable")
    assert not Path("/proc/x").exists()
    _refused(capsys, ["export", str(run_dir), "--out", "/proc/x.csv"], "--out /proc", "writable")
    assert not Path("/proc/x.csv").exists()
    argv = ["run", "ellipse", *SMALL, *QUIET, "--out", "/proc/jetracer"]
    _refused(capsys, argv, "--out /proc/jetracer", "cannot write")  # before the design
    # validate-model checks its folder before its minutes of circles, not after them
    _refused(capsys, ["validate-model", "--out", "/proc/v"], "--out /proc/v", "cannot write")
    assert not Path("/proc/v").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_run_connect_to_no_viewer(tmp_path, capsys):
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"  # nothing listens there
    out = tmp_path / "r"
    argv = ["run", "ellipse", *SMALL, "--no-figures", "--connect", url, "--out", str(out)]
    _refused(capsys, argv, f"no rerun viewer answers at {url}", "without --connect")
    assert not out.exists()


@pytest.mark.parametrize("port", ["99999", "0", "-1", "taken"])
def test_view_web_port(run_dir, tmp_path, capsys, port):
    rec = _copy(run_dir, tmp_path / "v")
    (rec / "recording.rrd").write_bytes(b"")  # never opened: the port is refused first
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        if port == "taken":
            port = str(s.getsockname()[1])
            words = f"--port {port} on 127.0.0.1 is not free"
        else:
            words = f"--port {port} is not a TCP port; give one in 1..65535"
        _refused(capsys, ["view", str(rec), "--web", "--port", port], words)


def test_export_never_overwrites_a_file_that_is_not_a_schedule(run_dir, tmp_path, capsys):
    d = _copy(run_dir, tmp_path / "e")
    summary = (d / "summary.json").read_bytes()
    _refused(capsys, ["export", str(d), "--out", str(d / "summary.json")], "is not a schedule")
    assert (d / "summary.json").read_bytes() == summary
    log = tmp_path / "log1.csv"  # the camera's log of a trial: the lab's data
    log.write_text("t,x,y,theta\n0,0,0,0\n0.1,0.01,0,0\n")
    before = log.read_bytes()
    _refused(capsys, ["export", str(d), "--out", str(log)], "is not a schedule")
    assert log.read_bytes() == before
    assert cli.main(["export", str(d), "--out", str(tmp_path / "s.csv")]) == 0
    assert cli.main(["export", str(d), "--out", str(tmp_path / "s.csv")]) == 0  # its own: ok


# ---------------------------------------------------------------------------------------
# 5. Ctrl-C while the command line starts


def test_an_interrupt_python_wrapped_is_the_interrupt(capsys):
    # Python 3.11 re-raises an exception of a class body's __set_name__ (a dataclass field
    # defined while a module imports) as RuntimeError("Error calling __set_name__") from it
    class Interrupting:
        def __set_name__(self, owner, name):
            raise KeyboardInterrupt

    def command():
        type("Late", (), {"field": Interrupting()})

    assert run_guarded(command) == 130
    assert capsys.readouterr().err == (
        "jetracer-ilc: interrupted (SIGINT); finished trials are kept\n"
    )

    def bug():
        raise RuntimeError("a bug") from ValueError("not an interrupt")

    with pytest.raises(RuntimeError, match="a bug"):  # bugs are not caught
        run_guarded(bug)
    with pytest.raises(JetracerError):  # (run_guarded's own contract, unchanged)
        raise JetracerError("x")


def _startup_traceback(err: str) -> bool:
    """A traceback from before the first line of the project runs: the interpreter's own
    start-up (`import site`), runpy or the installed script finding the package, which no
    program can handle (docs/reliability.md); no frame of the project's files."""
    return "Traceback" in err and not re.search(r'File "[^"]*/(scenarios|sim|ilc)/', err)


@pytest.mark.skipif(not LINUX, reason="signals to a child by PID: Linux")
@pytest.mark.parametrize("how", ["script", "module"])
def test_ctrl_c_in_the_first_50_ms(tmp_path, how):
    # SIGINT at 13 moments of the first 60 ms (seeded, so a rerun tries the same ones):
    # each ends with no output at all (killed before Python's handler exists), one line
    # and exit 130, or a traceback of the interpreter's own start-up. Before issue 28 the
    # imports of scenarios/cli.py and __main__.py's `import signal` printed tracebacks here
    # (seen at 20 ms and 46 ms of these moments).
    script = Path(sys.executable).with_name("jetracer-ilc")
    if how == "script" and not script.is_file():
        pytest.skip("the jetracer-ilc script is not installed beside this interpreter")
    head = [str(script)] if how == "script" else [sys.executable, "-m", "scenarios"]
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    delays = np.sort(np.random.default_rng(28).uniform(0.0, 0.06, 13))
    for k, delay in enumerate(delays):
        out = tmp_path / f"r{k}"
        argv = [*head, "run", "ellipse", "--trials", "1", *SMALL, *QUIET, "--out", str(out)]
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=120)[1]
        if (proc.returncode == -signal.SIGINT and err == "") or _startup_traceback(err):
            continue  # before Python's handler exists, or before the project's first line
        assert proc.returncode in (0, 130), (delay, proc.returncode, err)  # 0: it finished
        if proc.returncode == 130:
            assert err.count("\n") == 1 and "jetracer-ilc: interrupted (SIGINT)" in err, err
            assert not list(out.rglob("*.tmp"))
    # (which moments fall in the interpreter's start-up depends on the machine's load; the
    # rule holds at every one: tests/test_faults.py signals at a known later point)


# ---------------------------------------------------------------------------------------
# 6. every process the command starts ends with it


def _descendants(pid: int) -> list[int]:
    """Every live descendant of `pid` (Linux /proc, recursively)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has ended (nobody reaped it yet)


def _survivors(pids: list[int], within: float = 10.0) -> list[int]:
    """Those of `pids` still running `within` s from now ("a few seconds", with room for
    a busy machine: the writer finished a killed run's file in 0.06-0.08 s, idle)."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


def _wait_for(what, timeout: float = 60.0, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the command ended early: {proc.communicate()}")
        try:
            if what():
                return
        except Exception:  # noqa: BLE001 - not there yet
            pass
        time.sleep(0.02)
    raise AssertionError("timed out")


SIGNALS = [signal.SIGTERM, signal.SIGINT, signal.SIGKILL]


@pytest.mark.skipif(not LINUX, reason="/proc")
@pytest.mark.parametrize("when", ["mid-run", "at start"])
@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_the_recording_writer_ends_with_the_run(tmp_path, sig, when):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "scenarios", "run", "ellipse", "--trials", "400", *SMALL]
    proc = subprocess.Popen([*argv, "--no-figures", "--quiet", "--out", str(out)],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)  # fmt: skip
    if when == "mid-run":  # trials done and handed to the writer
        _wait_for(lambda: len(load_summary(out)["trials"]) >= 2, proc=proc)
    else:  # the writer has just been started, before the design
        _wait_for(lambda: _descendants(proc.pid), proc=proc)
    kids = _descendants(proc.pid)
    assert kids  # the recording's writer process
    proc.send_signal(sig)  # to the command's PID alone (the writer has its own session)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == {signal.SIGKILL: -9}.get(sig, 128 + sig), err
    assert _survivors(kids) == []


def _recording(tmp_path: Path) -> Path:
    run = tmp_path / "rec"
    argv = ["run", "ellipse", "--trials", "1", "--quiet", *SMALL, "--no-figures", "--out"]
    assert cli.main([*argv, str(run)]) == 0
    return run


@pytest.mark.slow
@pytest.mark.skipif(not LINUX, reason="/proc")
@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_the_web_viewer_ends_with_view(tmp_path, sig):
    run = _recording(tmp_path)
    port = _free_port()
    env = {**os.environ, "HOME": str(tmp_path / "home")}  # rerun's analytics config goes here
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenarios", "view", str(run), "--web", "--port", str(port)],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    kids: list[int] = []
    try:
        assert "web viewer of" in proc.stdout.readline()

        def serving() -> bool:
            with socket.create_connection(("127.0.0.1", port), timeout=1):
                return True

        _wait_for(serving, proc=proc)  # the server is up: every process it needs started
        kids = _descendants(proc.pid)
        assert kids
        proc.send_signal(sig)  # to the command's PID alone
        proc.wait(timeout=30)
        assert _survivors(kids) == [], "the web viewer outlived `view`"
    finally:  # whatever the outcome, leave nothing behind on the test machine
        for pid in [*kids, *_descendants(proc.pid), proc.pid]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=30)


# ---------------------------------------------------------------------------------------
# 7. real faults: a file-size limit, a folder made read-only


def _reference_trials(tmp_path: Path, trials: int) -> np.ndarray:
    out = tmp_path / "reference"
    argv = ["run", "ellipse", "--trials", str(trials), "--quiet", *SMALL, *QUIET]
    assert cli.main([*argv, "--out", str(out)]) == 0
    return load_trials(out)["state"]


@pytest.mark.skipif(not LINUX, reason="RLIMIT_FSIZE semantics of Linux")
def test_file_size_limit_is_one_line_and_keeps_the_finished_trials(tmp_path, capsys):
    # The disk "fills" at 20,000 bytes per file: a real limit of the kernel (setrlimit
    # RLIMIT_FSIZE in the child, SIGXFSZ ignored so that the write fails with EFBIG). The
    # trial store's pose column grows by 126 samples x 3 x 8 bytes = 3024 bytes a trial, so
    # it passes the limit in trial 7 (7 x 3024 = 21168), mid-run.
    limit = 20_000

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    out = tmp_path / "run"
    argv = [sys.executable, "-m", "scenarios", "run", "ellipse", "--trials", "20", *SMALL]
    res = subprocess.run([*argv, *QUIET, "--quiet", "--out", str(out)], cwd=REPO,
                         capture_output=True, text=True, preexec_fn=limited)  # fmt: skip
    assert res.returncode == 1, res.stderr
    err = res.stderr.splitlines()
    assert [ln for ln in err if ln.startswith("jetracer-ilc:")] == err[-1:], err
    assert err[-1].startswith("jetracer-ilc: error: File too large") and "ulimit -f" in err[-1]
    assert "Traceback" not in res.stderr
    assert not list(out.rglob("*.tmp"))
    kept = load_trials(out)["state"]  # the lab's data: every trial that finished
    assert len(kept) == len(load_summary(out)["trials"]) == 6  # 6 x 3024 = 18144 fit
    np.testing.assert_array_equal(kept, _reference_trials(tmp_path, 20)[: len(kept)])
    capsys.readouterr()


_PR_CAPBSET_DROP = 24  # linux/prctl.h
# root's capabilities that override file modes: CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH,
# CAP_FOWNER (linux/capability.h). Without them uid 0 obeys a folder's mode like any owner.
_OVERRIDES = (1, 2, 3)


def _without_overrides():
    """A preexec_fn that drops root's mode overrides from the child's bounding set, so
    after exec it has none (a process of an ordinary user, for the permission checks)."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def drop() -> None:
        for cap in _OVERRIDES:
            if prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
                os._exit(99)

    return drop


@pytest.mark.skipif(not LINUX, reason="Linux capabilities")
def test_out_made_read_only_mid_run_is_one_line_and_keeps_the_trials(tmp_path):
    # Tests run as root here, and root writes into a folder of mode 0555 (chmod does not
    # stop it): the run is started without root's mode overrides, as a user's run is, so
    # the kernel refuses its writes for real (EACCES) once the folder is made read-only.
    if os.geteuid() == 0:
        probe = subprocess.run([sys.executable, "-c", "pass"], preexec_fn=_without_overrides())
        if probe.returncode == 99:
            pytest.skip("cannot drop capabilities here (no CAP_SETPCAP)")
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "scenarios", "run", "ellipse", "--trials", "400", *SMALL]
    proc = subprocess.Popen([*argv, *QUIET, "--quiet", "--out", str(out)], cwd=REPO,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=_without_overrides())  # fmt: skip
    try:
        _wait_for(lambda: len(load_summary(out)["trials"]) >= 2, proc=proc)
        for folder in (out, out / "trials"):
            folder.chmod(0o555)
        err = proc.communicate(timeout=120)[1]
    finally:
        for folder in (out, out / "trials"):
            folder.chmod(0o755)
    assert proc.returncode == 1, err
    lines = err.splitlines()
    assert [ln for ln in lines if ln.startswith("jetracer-ilc:")] == lines[-1:], err
    assert lines[-1].startswith("jetracer-ilc: error: Permission denied") and "writable" in err
    assert not list(out.rglob("*.tmp"))
    kept = load_trials(out)["state"]  # every trial that finished is read back
    assert len(kept) == len(load_summary(out)["trials"]) >= 2
    np.testing.assert_array_equal(kept, _reference_trials(tmp_path, 400)[: len(kept)])
