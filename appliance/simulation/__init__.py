"""A rendered fingertip with known ground truth: geometry, reflectance, shadows, sensor.

Pure functions of numpy arrays; the simulated hardware backend wraps them.
"""
