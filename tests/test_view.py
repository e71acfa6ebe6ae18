"""`jetracer-ilc view`: bad input is one line and exit 2; `--web` serves the viewer page on
localhost (HTTP 200) from a recording, and the process group is cleaned up."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
from conftest import paper_ellipse_experiment

from sim.recording import Recorder
from sim.recording.viewer import free_port
from sim.robots.plant import World


def test_bad_run_dir_one_line_exit_2(cli, tmp_path):
    for run in (tmp_path / "missing", tmp_path):  # not there; a folder without a recording
        out = cli("view", str(run))
        assert out.returncode == 2
        assert out.stderr.count("\n") == 1 and "view:" in out.stderr, out.stderr
        assert "Traceback" not in out.stderr


@pytest.mark.slow
def test_view_web_serves_the_page(tmp_path):
    samples, result = paper_ellipse_experiment(1)
    run = tmp_path / "run"
    rec = Recorder(run / "recording.rrd", "view", {}, samples, 1, World("kinematic", 0.15, 0.16))
    rec.log_trial(1, result.trials[0], result.metrics[0])
    rec.close()
    port = free_port()
    env = {**os.environ, "HOME": str(tmp_path / "home")}  # rerun's analytics config goes here
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenarios", "view", str(run), "--web", "--port", str(port)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,  # its own process group: the CLI and the rerun server
    )
    try:
        line = proc.stdout.readline()
        url = line.split(" at ", 1)[1].split()[0]
        assert url.startswith(f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A")
        status, deadline = None, time.monotonic() + 60  # the server starts in a few seconds
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(url, timeout=5) as page:
                    status = page.status
                    body = page.read(2000).decode(errors="replace")
                break
            except OSError:
                time.sleep(0.3)
        assert status == 200, f"no page at {url}"
        assert "rerun" in body.lower()
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=20)
    assert proc.poll() is not None
