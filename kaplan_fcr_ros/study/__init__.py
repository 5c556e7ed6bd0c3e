"""
Studies over many parameter sets: sweeps (grids, samples) of a unit's parameters, each set
run through the programme's tests and scored, one table row per set (``kaplan-fcr sweep``);
their analyses and report; tuning cases side by side (``compare``) and a tuning optimizer
(``tune``). Pure core: no ROS.
"""
