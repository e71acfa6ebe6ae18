"""ILC theory for car-like robots: the paper's scheme as a differential linear repetitive process.

Knows nothing of MuJoCo or rerun. Conventions fixed once for the whole project:

- Angles in radians; heading theta measured from the world x axis, counter-clockwise.
- State / output x = y = [x, y, theta] (m, m, rad), C = I3 (eq. 26-27).
- Input u = [v, omega] (m/s, rad/s). Gain matrices K1, K2 have shape (2, 3):
  rows are the inputs (v, omega), columns the states (x, y, theta).
- Arrays of signals have fixed axes (trial, sample, channel); one trial is (sample, channel).
- Switched gains are stacked as (sector, 2, 3).
"""
