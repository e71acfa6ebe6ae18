"""The real robot's side: the file loop (robot_loop.py), calibration schedules and fit-
car (the MuJoCo twin fitted to camera logs).
"""
