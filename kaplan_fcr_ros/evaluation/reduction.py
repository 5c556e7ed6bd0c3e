"""Reduction factors: the largest factor in the allowed range for which a check passes."""

import numpy as np


def largest_factor(passes, k_min, k_max=1.0, step=0.001):
    """
    The largest ``k`` in ``[k_min, k_max]`` (on a grid of ``step``) with ``passes(k)``,
    or None when none passes.
    """
    for k in np.arange(k_max, k_min - step / 2, -step):
        if passes(float(k)):
            return round(float(k), 6)
    return None
