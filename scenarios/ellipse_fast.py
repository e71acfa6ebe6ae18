"""Built-in scenario 'ellipse_fast' as a script; takes the options of jetracer-ilc run."""

from scenarios.cmd_run import script

if __name__ == "__main__":
    raise SystemExit(script("ellipse_fast"))
