"""The normal damping coefficient beta from the requested restitution, for a normal law
given as its dimensionless collision (the parts ``hertz`` and ``hooke`` call this).

In units of the impact, a damped collision obeys x'' = -F(x, x'; b) with |beta| = b; the
bodies part when the force would turn tensile (the no-tension clip), and the restitution is
minus the velocity then. ``calibrated_beta`` solves for the b whose collision rebounds at
exactly the requested restitution (at any impact speed, since the units scale out)."""

from __future__ import annotations

import math

from scipy import integrate, optimize

#: the collision is integrated to these tolerances (dimensionless): restitutions to ~1e-10
RESTITUTION_RTOL = 1e-11
RESTITUTION_ATOL = 1e-13
#: ... and beta is solved to this tolerance
BETA_TOL = 1e-12
#: the largest |beta| searched (a restitution below 1e-6 needs less)
BETA_MAX = 20.0


def restitution_of(b: float, force) -> float:
    """Restitution of the dimensionless collision x'' = -max(force(x, v, b), 0) from x = 0,
    v = 1, ended when rebounding and the force reaches zero."""
    if b == 0.0:
        return 1.0

    def rhs(_s, y):
        return [y[1], -max(force(y[0], y[1], b), 0.0)]

    def parted(_s, y):  # rebounding and the force has reached zero
        return force(y[0], y[1], b) if y[1] < 0.0 else 1.0

    parted.terminal = True
    parted.direction = -1
    sol = integrate.solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], events=parted, rtol=RESTITUTION_RTOL,
                              atol=RESTITUTION_ATOL, max_step=0.01)  # fmt: skip
    return float(-sol.y_events[0][0][1]) if sol.t_events[0].size else float(-sol.y[1, -1])


def check_restitution(restitution: float) -> float:
    e = float(restitution)
    if not 0.0 < e <= 1.0:
        raise ValueError(f"restitution = {e!r} is out of range: it must be in (0, 1]")
    return e


def calibrated_beta(restitution: float, force) -> float:
    """beta (<= 0) whose dimensionless collision ``force`` rebounds at ``restitution``."""
    e = check_restitution(restitution)
    if e == 1.0:
        return 0.0
    b = optimize.brentq(lambda b: restitution_of(b, force) - e, 0.0, BETA_MAX, xtol=BETA_TOL, rtol=BETA_TOL)
    return -b


def liggghts_beta(restitution: float) -> float:
    """LIGGGHTS' closed form ln e / sqrt(ln^2 e + pi^2): exact for a linear spring whose force may turn tensile."""
    e = check_restitution(restitution)
    if e == 1.0:
        return 0.0
    return math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)


DAMPING_MODES = ("calibrated", "liggghts")


def beta(restitution: float, damping: str, force) -> float:
    """beta for ``restitution`` by the ``damping`` mode ("calibrated" or "liggghts")."""
    if damping == "liggghts":
        return liggghts_beta(restitution)
    if damping != "calibrated":
        raise ValueError(f"damping = {damping!r} is not one of 'calibrated', 'liggghts'")
    return calibrated_beta(restitution, force)
