"""Built-in scenario 'u_shape': `python -m scenarios.u_shape [--plant mujoco] [--trials N] ...`."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("u_shape"))
