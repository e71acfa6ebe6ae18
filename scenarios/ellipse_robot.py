"""Built-in scenario 'ellipse_robot': `python -m scenarios.ellipse_robot [--trials N] ...`."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("ellipse_robot"))
