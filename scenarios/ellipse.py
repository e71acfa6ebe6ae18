"""Built-in scenario 'ellipse': `python -m scenarios.ellipse [--plant mujoco] [--trials N] ...`."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("ellipse"))
