"""kaplan_fcr_ros: Nordic FCR prequalification test bench for a simulated Kaplan unit."""

__version__ = '0.1.0'

#: Fixed simulation and measurement step (s): 100 Hz everywhere (docs/model.md, Simulation).
DT = 0.01
#: Steps per second.
RATE_HZ = 100
#: Nominal grid frequency (Hz).
F_NOMINAL = 50.0
#: The FCR products a unit is prequalified for, in the order every table shows them.
PRODUCTS = ('fcr-n', 'fcr-d-up', 'fcr-d-down')
