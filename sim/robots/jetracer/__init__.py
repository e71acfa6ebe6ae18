"""The MuJoCo JetRacer: its plant (plant.py) and tyre model (tyre.py); its model file is
sim/models/jetracer.xml (package data).
"""
