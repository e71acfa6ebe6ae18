"""Built-in scenario 'lissajous': `python -m scenarios.lissajous [--plant mujoco] ...`."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("lissajous"))
