"""The lab's programs around the file loop (docs/lab_programs.md).

- carlab.player: plays a schedule CSV on the car (Python 3.6+, standard library only, so it
  runs on the JetRacer's Jetson Nano without the rig installed).
- carlab.aruco_logger: turns an overhead camera's frames of an ArUco marker into the trial
  log that `jetracer-ilc learn --trial` reads (numpy and OpenCV, the `camera` extra).
- carlab.sim_camera: the MuJoCo car with a marker on its roof seen by an overhead camera,
  rendered headless, to test the logger against the simulator's true pose.

This file imports nothing, so `python3 -m carlab.player` on the car loads the player alone.
"""
