"""
Normal operation (a replayed grid frequency): informational statistics, no requirement.
"""

import numpy as np

from .results import Result


def score_replay_run(result, t, f, p, signals, meta, settings, data, partial=False):
    """
    The replay kind's scorer (:mod:`kaplan_fcr_ros.kinds`): the standard deviation of power
    and flow and the guide vanes' travel, as informational rows (``passed`` None).
    """
    flow = signals.get('flow')
    result.results.append(Result('normal-operation', 'power_std_mw', float(np.std(p)),
                                 None, 'MW', None))
    if flow is not None:
        result.results.append(Result('normal-operation', 'flow_std_pu',
                                     float(np.std(flow)), None, 'pu', None))
    gv = signals.get('gv_position')
    if gv is not None:
        result.results.append(Result('normal-operation', 'gv_travel_pu',
                                     float(np.sum(np.abs(np.diff(gv)))), None, 'pu', None))
    result.info = {}
