"""Plants and the trial loop: the kinematic bicycle (the paper's simulation) and the MuJoCo
JetRacer, the references, scenario files, the experiment loop, recordings and figures.

Subpackages (docs/architecture.md, "Layers"): robots (the registry and the plants),
scenario, run, lab (the real robot's side), sweeps, validation; recording and figures.

Axes as in `ilc`: signals are (trial, sample, channel); states [x, y, theta] (m, m, rad),
inputs [v, omega] (m/s, rad/s).
"""
