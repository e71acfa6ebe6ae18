"""What a user runs: the `jetracer-ilc` command line, and the built-in scenarios as data (the
*.toml files of this folder, read by sim/scenario/scenario_files.py; no module here defines one)."""
