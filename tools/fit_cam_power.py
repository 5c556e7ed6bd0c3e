"""
Reproduce the cam power cubic of the synthetic characteristic (kaplan_fcr_ros/model/synthetic.py).

Weighted least squares of a cubic ``P_cam(Y)`` (MW at 33.4 m) against reference/calibration.md:
each FCR-D capacity weighted to 3 % (half its 6 % tolerance), each absolute power to 8 % and
each FCR-N capacity (TSO formula, mean of up and down) to 10 %. Prints the coefficients.
"""

import numpy as np
from scipy.optimize import least_squares

FCR_D = [(0.45, 0.65, 12.485), (0.45, 0.55, 6.132), (0.62, 0.82, 14.968), (0.70, 0.80, 7.963),
         (0.50, 0.60, 5.978), (0.55, 0.75, 13.587), (0.65, 0.75, 6.728)]
ABSOLUTE = [(0.45, 17.0), (0.50, 19.7), (0.60, 27.2), (0.65, 29.9), (0.70, 33.4)]
FCR_N = [(0.60, 0.15, 10.465), (0.50, 0.05, 3.011), (0.70, 0.15, 11.435), (0.65, 0.05, 3.343)]


def residuals(c):
    r = [(np.polyval(c, b) - np.polyval(c, a) - v) / v / 0.03 for a, b, v in FCR_D]
    r += [(np.polyval(c, y) - v) / v / 0.08 for y, v in ABSOLUTE]
    r += [((np.polyval(c, y + d) - np.polyval(c, y - d)) / 2 - v) / v / 0.10
          for y, d, v in FCR_N]
    return np.array(r)


if __name__ == '__main__':
    fit = least_squares(residuals, np.zeros(4))
    print('CAM_POWER_MW =', tuple(round(float(x), 4) for x in fit.x))
