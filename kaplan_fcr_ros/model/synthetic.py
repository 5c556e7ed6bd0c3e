"""
The default unit's synthetic Kaplan characteristic.

The study's characteristic is proprietary. This one has the same form (``M`` and ``P0`` tables,
101 x 101) and is built to meet reference/calibration.md:

* along the cam, at ``h_act = 33.4 m``, power follows a cubic ``P_cam(Y)`` fitted by weighted
  least squares to the study's theoretical FCR-D and FCR-N capacities and to the unit's
  measured absolute power (``CAM_POWER_MW``; the fit is reproduced by ``tools/fit_cam_power.py``);
* the best runner angle for each GV opening is the study's fifth-order combination polynomial
  at 36 m head (``STUDY_CAM``), so the fitted combination curve lands on it;
* off the cam, power falls off as ``1 - OFF_CAM_LOSS * (alpha - alpha*(Y))**2``, smooth and
  cheap near the cam (the study: slightly off-cam operation costs little power);
* ``P0`` is a constant head-independent loss (``NO_LOAD_LOSS_PU``), ``M`` carries the rest, so
  the head scaling ``M * h_act/h_nom + P0`` is meaningful.
"""

import numpy as np

from .characteristic import AXIS, TurbineCharacteristic

#: Cam power at the test head (MW), highest power first; from tools/fit_cam_power.py.
CAM_POWER_MW = (156.3672, -259.655, 203.7732, -36.209)
#: The study's combination curve at 36 m head (docs/model.md), highest power first.
STUDY_CAM = (-11.61, 29.37, -27.61, 12.06, -1.258, 0.02381)
#: Relative power lost per pu^2 of runner angle off the cam.
OFF_CAM_LOSS = 3.0
#: Head-independent loss (pu of P_nom).
NO_LOAD_LOSS_PU = 0.03
#: The calibration conditions (reference/calibration.md).
RATED_POWER_MW = 48.0
NOMINAL_HEAD_M = 33.0
TEST_HEAD_M = 33.4


def synthetic_kaplan():
    """Build the default characteristic (deterministic; no random numbers)."""
    gv = AXIS[:, None]
    alpha = AXIS[None, :]
    cam_alpha = np.clip(np.polyval(STUDY_CAM, gv), 0.0, 1.0)
    cam_pu = np.polyval(CAM_POWER_MW, gv) / RATED_POWER_MW
    # At the test head, cam power = M_cam * (h_act/h_nom) - loss.
    m_cam = (cam_pu + NO_LOAD_LOSS_PU) * NOMINAL_HEAD_M / TEST_HEAD_M
    M = np.maximum(m_cam, 0.0) * (1.0 - OFF_CAM_LOSS * (alpha - cam_alpha) ** 2)
    P0 = np.full_like(M, -NO_LOAD_LOSS_PU)
    return TurbineCharacteristic(M, P0, 'synthetic_kaplan')


def index_test_points(rated_power_mw, head_ratio, n=300, seed=7, noise_mw=0.1):
    """
    ``(gv, blade, power_mw)`` of ``n`` index tests on the synthetic characteristic, as they
    would sample a unit: GV uniform on [0.3, 1] pu, blade angle within +-0.25 pu of the study
    cam, power at ``head_ratio`` (h_act / h_nom) with Gaussian noise of ``noise_mw``
    (``tools/make_index_tests.py`` writes examples/index_tests.csv from them; the tests of
    ``kaplan-fcr characteristic`` draw the same points).
    """
    rng = np.random.default_rng(seed)
    gv = rng.uniform(0.3, 1.0, n)
    blade = np.clip(np.clip(np.polyval(STUDY_CAM, gv), 0, 1) + rng.uniform(-0.25, 0.25, n),
                    0, 1)
    power = synthetic_kaplan().power(gv, blade, head_ratio) * rated_power_mw
    return gv, blade, power + rng.normal(0, noise_mw, n)
