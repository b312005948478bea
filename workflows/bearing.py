"""The plane-strain bearing capacity of a pile tip from a measured friction angle: the closed form the records
read the DEM's R_p + R_s against.

A strip of width B (the pile's diameter D, plugged) at depth D_f below the surface, in a cohesionless soil of
friction angle φ under the overburden q0 (the vertical stress of the soil above the tip level) and unit weight γ:

    q_u = q0 · N_q · d_q + ½ · γ · B · N_γ                        (per unit area; × B gives N/m)
    N_q = e^(π tan φ) · tan²(45° + φ/2)                           (Prandtl 1921, Reissner 1924)
    N_γ = 2 (N_q + 1) tan φ                                       (Vesić 1973)
    d_q = 1 + 2 tan φ (1 − sin φ)² · k,  k = D_f/B for D_f/B ≤ 1, else arctan(D_f/B)   (Brinch Hansen 1970)

Plane strain: every shape factor is 1. The depth factor of the N_γ term is 1 (Brinch Hansen). The strip ignores
the pile's shaft and the soil's compressibility (the settlement at which q_u is reached), so it says what the
bed's strength allows at failure, not what 0.1 D of settlement mobilises.
"""
import math
from typing import Dict


def n_q(phi_deg: float) -> float:
    t = math.tan(math.radians(phi_deg))
    return math.exp(math.pi * t) * math.tan(math.radians(45.0 + 0.5 * phi_deg)) ** 2


def n_gamma(phi_deg: float) -> float:
    return 2.0 * (n_q(phi_deg) + 1.0) * math.tan(math.radians(phi_deg))


def d_q(phi_deg: float, depth: float, width: float) -> float:
    r = depth / width
    k = r if r <= 1.0 else math.atan(r)
    p = math.radians(phi_deg)
    return 1.0 + 2.0 * math.tan(p) * (1.0 - math.sin(p)) ** 2 * k


def strip_capacity(phi_deg: float, q0: float, gamma: float, width: float, depth: float) -> Dict[str, float]:
    """q_u (Pa) and its terms, and Q = q_u · B (N per metre of thickness)."""
    nq, ng, dq = n_q(phi_deg), n_gamma(phi_deg), d_q(phi_deg, depth, width)
    qu = q0 * nq * dq + 0.5 * gamma * width * ng
    return {"phi": phi_deg, "N_q": nq, "N_gamma": ng, "d_q": dq, "q_u": qu, "Q": qu * width}


def phi_for(Q: float, q0: float, gamma: float, width: float, depth: float) -> float:
    """The friction angle at which the strip carries Q (N/m): bisection on a capacity that rises with φ."""
    lo, hi = 1.0, 60.0
    if not (strip_capacity(lo, q0, gamma, width, depth)["Q"] < Q < strip_capacity(hi, q0, gamma, width, depth)["Q"]):
        return math.nan
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if strip_capacity(mid, q0, gamma, width, depth)["Q"] < Q:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# Friction angles from SPT N-values, as the Japan Road Association's Specifications for Highway Bridges (Part IV,
# substructures) give them in the form commonly quoted from its 2012 and 1996 editions (N > 5; the study's layers:
# surface N = 10, bearing N = 50). These are the field soil's angles the study's N-values imply; pilebed measures
# its bed's own by biaxial tests and reads the two side by side.
def phi_jra_2012(N: float, sigma_v_kpa: float) -> float:
    """φ = 4.8 ln N1 + 21 with N1 = 170 N / (σ'v + 70), σ'v in kN/m² (degrees)."""
    return 4.8 * math.log(170.0 * N / (sigma_v_kpa + 70.0)) + 21.0


def phi_jra_1996(N: float) -> float:
    """φ = 15 + √(15 N), at most 45° (degrees)."""
    return min(45.0, 15.0 + math.sqrt(15.0 * N))
