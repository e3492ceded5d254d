"""Regenerate tests/data/area_reference.json: superquadric surface areas by adaptive
QUADPACK integration (scipy dblquad) of |r_eta x r_omega| in the classical
spherical-product parametrisation r = (a C^E1(eta) C^E2(w), b C^E1(eta) S^E2(w), c S^E1(eta)),
E = 2/e. This is independent of sqdem's own area quadrature (a polar-angle
parametrisation with graded Gauss-Legendre panels). Slow: minutes.

    python tests/data/make_area_reference.py
"""

import json
import math
import pathlib

import numpy as np
from scipy import integrate

SHAPES = [
    ((1.0, 1.0, 1.0), (2.0, 2.0)),
    ((1.0, 1.0, 1.0), (4.0, 4.0)),
    ((1.0, 1.0, 1.0), (10.0, 10.0)),
    ((1.0, 1.0, 1.0), (20.0, 20.0)),
    ((1.0, 2.0, 3.0), (2.0, 2.0)),
    ((1.0, 2.0, 3.0), (10.0, 10.0)),
    ((0.5, 1.0, 2.0), (3.0, 7.0)),
    ((2.0, 1.0, 0.5), (8.0, 2.5)),
    ((1.0, 1.0, 5.0), (4.0, 4.0)),
    ((1.0, 0.2, 1.0), (2.0, 12.0)),
]


def area(a, b, c, e1, e2):
    E1, E2 = 2.0 / e1, 2.0 / e2

    def integrand(om, eta):
        ce, se, co, so = math.cos(eta), math.sin(eta), math.cos(om), math.sin(om)
        CE, CO, SO = ce**E1, co**E2, so**E2
        dCE, dSE = -E1 * ce ** (E1 - 1) * se, E1 * se ** (E1 - 1) * ce
        dCO, dSO = -E2 * co ** (E2 - 1) * so, E2 * so ** (E2 - 1) * co
        r_eta = np.array([a * dCE * CO, b * dCE * SO, c * dSE])
        r_om = np.array([a * CE * dCO, b * CE * dSO, 0.0])
        return float(np.linalg.norm(np.cross(r_eta, r_om)))

    lo, hi = 1e-300, math.pi / 2 - 1e-16
    value, err = integrate.dblquad(integrand, lo, hi, lo, hi, epsabs=0, epsrel=1e-11)
    return 8.0 * value


if __name__ == "__main__":
    rows = [{"semi_axes": ax, "blockiness": e, "area": area(*ax, *e)} for ax, e in SHAPES]
    out = pathlib.Path(__file__).parent / "area_reference.json"
    out.write_text(json.dumps(rows, indent=1) + "\n")
    print(f"wrote {out}")
