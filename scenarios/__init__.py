"""What a user runs: the `jetracer-ilc` command line and the built-in scenario scripts."""
