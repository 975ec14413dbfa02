"""Calibration of the rig: LED directions and positions, flat-field gains, pitch and lens.

Pure functions, arrays in and results out: ``sphere`` (LED directions from a chrome
sphere's highlights), ``triangulate`` (LED positions from several sphere placements),
``flatfield`` (gain maps from a white target), ``lens`` (pixel pitch and radial distortion
from a checkerboard), ``record`` (the calibration folder on disk) and ``apply`` (what the
pipeline calls to use a calibration).
"""
