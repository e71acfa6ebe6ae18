"""Built-in scenario 'ellipse_slow': `python -m scenarios.ellipse_slow [--plant mujoco] ...`."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("ellipse_slow"))
