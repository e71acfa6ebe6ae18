"""Checks of the plants: the Plant protocol's conformance (check.py) and the MuJoCo car
against the kinematic theory (validate.py).
"""
