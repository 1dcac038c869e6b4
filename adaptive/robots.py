"""Robot parameter sets: the seed paper's bodies and an Astrobee-like robot.

The paper's sets are defined in docs/experiments.md#parameter-sets.

All are :class:`~adaptive.inertia.InertialParameters` about the body reference point B.
"""

from __future__ import annotations

import numpy as np

from adaptive.inertia import InertialParameters, inertia_from_vector6

__all__ = ["ASTROBEE", "PAPER_MAIN", "PAPER_SET_I", "PAPER_SET_II", "PAPER_SET_III", "PRESETS"]

#: The seed paper's main robot (Space CoBot-like): m = 5 kg.
PAPER_MAIN = InertialParameters(
    5.0, np.array([0.05, 0.1, 0.05]), inertia_from_vector6([1.5, 2.0, 3.0, 0.1, 0.2, 0.3])
)
#: Parameter set (i) of the paper's Table I.
PAPER_SET_I = InertialParameters(
    10.0,
    np.array([-0.08, 0.06, 0.15]),
    inertia_from_vector6([2.08, 3.19, 4.06, -0.0487, 0.0739, -0.0655]),
)
#: Parameter set (ii).
PAPER_SET_II = InertialParameters(
    5.0, np.array([0.1, 0.2, 0.1]), inertia_from_vector6([5.0, 5.0, 5.0, 0.0, 0.0, 0.0])
)
#: Parameter set (iii): a small body with r = 0.
PAPER_SET_III = InertialParameters(
    6.047, np.zeros(3), inertia_from_vector6([0.0453, 0.0417, 0.0519, 0.0, 0.0, 0.0])
)
#: Astrobee-like free-flyer: 9.58 kg, inertia about its CoM diag(0.153, 0.143, 0.162) kg m²,
#: body frame at the CoM.
ASTROBEE = InertialParameters.from_com_inertia(9.58, np.zeros(3), np.diag([0.153, 0.143, 0.162]))

#: Presets by name, as accepted by the environments' ``robot=`` argument.
PRESETS: dict[str, InertialParameters] = {
    "paper": PAPER_MAIN,
    "paper_i": PAPER_SET_I,
    "paper_ii": PAPER_SET_II,
    "paper_iii": PAPER_SET_III,
    "astrobee": ASTROBEE,
}
