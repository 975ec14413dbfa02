"""A rendered fingertip with known ground truth, and the calibration targets of the rig.

Geometry, reflectance, shadows, sensor: pure functions of numpy arrays; the simulated
hardware backend wraps them.
"""
