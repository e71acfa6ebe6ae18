"""One run: everything it is built of (build.py), the runner, the trial loop
(experiment.py), metrics, the run directory, learned schedules, progress, comparisons,
the design cache and the figure workers.
"""
