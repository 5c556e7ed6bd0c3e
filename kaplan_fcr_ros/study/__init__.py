"""
Studies over many parameter sets: sweeps (grids, samples) of a unit's parameters, each set
run through the programme's tests and scored, one table row per set (``kaplan-fcr sweep``).
Pure core: no ROS.
"""
