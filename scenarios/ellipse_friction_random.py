"""Built-in scenario 'ellipse_friction_random' as a script (options of jetracer-ilc run)."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("ellipse_friction_random"))
