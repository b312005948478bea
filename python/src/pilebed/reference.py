"""The study's reference numbers (Katayama & Matsushima): its Table 2 and the ratios it quotes. For comparison
only: the study's particles and bed are not pilebed's."""
from __future__ import annotations

from typing import Dict, Tuple

# Table 2: tip resistance at settlement 0.1 D, kN per metre of thickness; R_t = R_p + R_s as the table sums it.
TABLE2: Dict[str, Dict[str, int]] = {
    "single_open": {"R_t": 28412, "R_p": 25504, "R_s": 2870},
    "three_open": {"R_t": 23054, "R_p": 21360, "R_s": 1503},
    "three_closed": {"R_t": 19185, "R_p": 15400, "R_s": 3785},
}
# The group-pile reduction ratios it quotes, (R_p + R_s) of the centre pile over the single pile's.
GROUP_RATIO: Dict[str, float] = {"three_open": 0.81, "three_closed": 0.68}
# R_p / R_t of the single open pile, as its text gives it.
RP_OVER_RT_SINGLE: Tuple[float, float] = (0.85, 0.90)
# The load-test average of the tip resistance per unit area, kN/m².
Q_T_KN_M2 = 7000.0
# The bearing layer (its Section 2): SPT N and friction angle.
BEARING_LAYER = {"N": 50, "phi_deg": 30.0}


def ratio(case: str, key: str = "R_t") -> float:
    """Table 2's ratio of a case to the single open pile."""
    return TABLE2[case][key] / TABLE2["single_open"][key]
