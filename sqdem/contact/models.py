"""Contact force laws (Hertz or Hooke normal force, Mindlin tangential spring, rolling
resistance): small scalar evaluators plus the loops that apply them to the detected
contacts (DESIGN.md §8: laws as evaluators).

Conventions (DESIGN.md §3): overlap delta > 0 (m), unit normal n from i to j, the force
on i is -F n with F >= 0 (repulsive; the normal force is never tensile: where damping
would pull, the force is clipped to zero), torques use the lever arm from each centre to
the one contact point, so every pair conserves linear and angular momentum to round-off.

Hertz: F = 4/3 E* sqrt(R* delta) delta + gamma_n ddelta/dt, with the damping of the
LIGGGHTS-type model gamma_n = 2 sqrt(5/6) |beta| sqrt(2 E* sqrt(R* delta) m*). In units of
the impact, the collision obeys x'' = -x^(3/2) - sqrt(5) |beta| x^(1/4) x', so the
restitution depends on beta alone; ``damping_beta`` finds the beta whose collision (with
the no-tension clip) rebounds with the requested restitution, instead of LIGGGHTS' closed
form beta = ln e / sqrt(ln^2 e + pi^2), which only holds for a linear spring without the
clip (that one is kept as ``damping="liggghts"`` to reproduce LIGGGHTS runs).
"""

from __future__ import annotations

import math
from functools import lru_cache

from numba import njit, prange
from scipy import integrate, optimize

from .._jit import kernel
from .detect import VERIFY_INTERVAL, _body_hessian_forms, _tangent_basis, is_sphere, stagger

SQRT_5_6 = math.sqrt(5.0 / 6.0)


NORMAL_HERTZ = 0
NORMAL_HOOKE = 1
NORMAL_MODELS = {"hertz": NORMAL_HERTZ, "hooke": NORMAL_HOOKE}


def _restitution(b: float, model: str = "hertz") -> float:
    """Restitution of the dimensionless damped collision with |beta| = b, the force
    clipped at zero (the bodies part when it would turn tensile). Hertz:
    x'' = -x^(3/2) - sqrt(5) b x^(1/4) x'; Hooke: x'' = -x - 2 b x' (units of the impact)."""
    if b == 0.0:
        return 1.0
    if model == "hertz":
        c = math.sqrt(5.0) * b

        def force(x, v):
            xp = max(x, 0.0)
            return xp**1.5 + c * xp**0.25 * v
    else:

        def force(x, v):
            return max(x, 0.0) + 2.0 * b * v

    def rhs(_s, y):
        return [y[1], -max(force(y[0], y[1]), 0.0)]

    def parted(_s, y):  # rebounding and the force has reached zero
        return force(y[0], y[1]) if y[1] < 0.0 else 1.0

    parted.terminal = True
    parted.direction = -1
    sol = integrate.solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], events=parted, rtol=1e-11, atol=1e-13,
                              max_step=0.01)  # fmt: skip
    return float(-sol.y_events[0][0][1]) if sol.t_events[0].size else float(-sol.y[1, -1])


@lru_cache(maxsize=256)
def damping_beta(restitution: float, damping: str = "calibrated", model: str = "hertz") -> float:
    """beta (< 0, dimensionless) for the requested normal restitution in (0, 1].

    ``"calibrated"`` (default): solved so that the simulated collision of the normal
    ``model`` ("hertz" or "hooke", with the no-tension clip) rebounds at exactly that
    restitution, at any impact speed; ``"liggghts"``: LIGGGHTS' closed form
    ln e / sqrt(ln^2 e + pi^2), exact for a linear spring whose force may turn tensile."""
    e = float(restitution)
    if not 0.0 < e <= 1.0:
        raise ValueError(f"restitution = {e!r} is out of range: it must be in (0, 1]")
    if model not in NORMAL_MODELS:
        raise ValueError(f"normal_model = {model!r} is not one of {sorted(NORMAL_MODELS)}")
    if e == 1.0:
        return 0.0
    if damping == "liggghts":
        return math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    if damping != "calibrated":
        raise ValueError(f"damping = {damping!r} is not one of 'calibrated', 'liggghts'")
    b = optimize.brentq(lambda b: _restitution(b, model) - e, 0.0, 20.0, xtol=1e-12, rtol=1e-12)
    return -b


@njit(cache=True, error_model="numpy", inline="always")
def hertz_normal_force(overlap, overlap_rate, r_eff, e_eff, m_eff, beta):
    """Normal force magnitude (N, >= 0) of the damped Hertz law.

    overlap (m), overlap_rate d(overlap)/dt (m/s, > 0 while approaching), r_eff (m),
    e_eff = E* (Pa), m_eff (kg), beta (dimensionless, <= 0)."""
    root = math.sqrt(r_eff * overlap)
    elastic = 4.0 / 3.0 * e_eff * root * overlap
    gamma = 2.0 * SQRT_5_6 * (-beta) * math.sqrt(2.0 * e_eff * root * m_eff)
    return max(elastic + gamma * overlap_rate, 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def hooke_stiffness(r_eff, e_eff, m_eff, velocity):
    """Linear normal stiffness k_n (N/m) of LIGGGHTS' hooke model: the spring whose
    maximum overlap at the characteristic impact ``velocity`` (m/s) equals Hertz's,
    k_n = 16/15 sqrt(R*) E* (15 m* v^2 / (16 sqrt(R*) E*))^(1/5)."""
    root_r = math.sqrt(r_eff)
    return 16.0 / 15.0 * root_r * e_eff * (15.0 * m_eff * velocity * velocity / (16.0 * root_r * e_eff)) ** 0.2


@njit(cache=True, error_model="numpy", inline="always")
def normal_force(model, overlap, overlap_rate, r_eff, e_eff, m_eff, beta, hooke_velocity):
    """Normal force magnitude (N, >= 0) and tangential stiffness scale sqrt(R* delta) (m)
    of the normal ``model``: NORMAL_HERTZ (hertz_normal_force) or NORMAL_HOOKE,
    F = k_n delta + 2 |beta| sqrt(k_n m*) ddelta/dt with k_n = hooke_stiffness(...)."""
    if model == NORMAL_HERTZ:
        return hertz_normal_force(overlap, overlap_rate, r_eff, e_eff, m_eff, beta), math.sqrt(r_eff * overlap)
    k = hooke_stiffness(r_eff, e_eff, m_eff, hooke_velocity)
    # the tangential spring is k_t = 4 G*/E* k_n, as for Hertz-Mindlin: 8 G* a = k_n (tangent) 4 G*/E*
    return max(k * overlap - 2.0 * beta * math.sqrt(k * m_eff) * overlap_rate, 0.0), k / (2.0 * e_eff)


def effective_modulus(e_i: float, nu_i: float, e_j: float, nu_j: float) -> float:
    """E* (Pa): 1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j."""
    return 1.0 / ((1.0 - nu_i**2) / e_i + (1.0 - nu_j**2) / e_j)


def hertz_reference(r_eff: float, e_eff: float, m_eff: float, speed: float) -> tuple[float, float]:
    """Undamped Hertz impact, analytic: (maximum overlap (m), contact duration (s)).

    delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5); t_c = 2.94328 delta_max / v
    (Johnson, Contact Mechanics, 1985, section 11.4)."""
    delta_max = (15.0 * m_eff * speed**2 / (16.0 * e_eff * math.sqrt(r_eff))) ** 0.4
    return delta_max, 2.94328 * delta_max / speed


# --- effective radius ---------------------------------------------------------------------
RADIUS_CURVATURE = 0
RADIUS_VOLUME_EQUIVALENT = 1
CURVATURE_RADIUS_LIMITS = (0.01, 10.0)  # x min / max semi-axis: flat faces and sharp edges


@njit(cache=True, error_model="numpy")
def surface_radius(q, s, nx, ny, nz, r_volume, mode):
    """Radius (m) of body (orientation q, shape s = (a, b, c, e1, e2)) at the surface point
    whose outward normal is the world unit n.

    mode RADIUS_CURVATURE: the Gaussian radius sqrt(rho1 rho2) of the principal radii of
    curvature there (the eigenvalues of the support function's Hessian in the tangent
    plane), each clamped to [0.01 min(a, b, c), 10 max(a, b, c)] so that stiffness stays
    finite on flat faces and sharp edges; exact (= r) for spheres. mode
    RADIUS_VOLUME_EQUIVALENT: r_volume, LIGGGHTS' default, blind to where the contact is."""
    if mode == RADIUS_VOLUME_EQUIVALENT:
        return r_volume
    if is_sphere(s):
        return s[0]
    e1x, e1y, e1z, e2x, e2y, e2z = _tangent_basis(nx, ny, nz)
    h11, h12, h22 = _body_hessian_forms(q, s, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, False)
    # principal radii: the eigenvalues of the 2 x 2 tangent Hessian, each clamped
    half_trace = 0.5 * (h11 + h22)
    root = math.sqrt(max(0.25 * (h11 - h22) ** 2 + h12 * h12, 0.0))
    lo = CURVATURE_RADIUS_LIMITS[0] * min(s[0], s[1], s[2])
    hi = CURVATURE_RADIUS_LIMITS[1] * max(s[0], s[1], s[2])
    rho1 = min(max(half_trace + root, lo), hi)
    rho2 = min(max(half_trace - root, lo), hi)
    return math.sqrt(rho1 * rho2)


@njit(cache=True, error_model="numpy", inline="always")
def _row_radius(q, i, s, nx, ny, nz, r_volume, mode):
    """surface_radius of row i (a sphere's radius directly; the orientation passed as a
    tuple, not an array view, to keep reference counting out of the loop)."""
    if mode == RADIUS_CURVATURE and is_sphere(s):
        return s[0]
    return surface_radius((q[i, 0], q[i, 1], q[i, 2], q[i, 3]), s, nx, ny, nz, r_volume[i], mode)


#: a held contact radius is re-evaluated when the current one differs from it by more than this factor
RADIUS_REFRESH_FACTOR = 2.0


@njit(cache=True, error_model="numpy", inline="always")
def _radius_due(state, row, step, keys):
    """Whether contact ``row`` needs its current radius this step (for _held_radius): when
    it starts, and every VERIFY_INTERVAL steps (staggered by the ids in keys[row], see
    detect.stagger) to catch a material change; the curvature's Hessian costs more than the
    force itself."""
    return state[row, 3] <= 0.0 or (stagger(keys, row) + step) % VERIFY_INTERVAL == 0


@njit(cache=True, error_model="numpy", inline="always")
def _held_radius(state, row, r_now):
    """Effective radius (m) a contact uses, and 1 if a held radius was refreshed, else 0.

    The radius is taken when the contact starts and held (state[row, 3]) for its life: Hertz's
    law is the gradient of the elastic energy 8/15 E* sqrt(R) delta^(5/2) only for a fixed
    R, so letting R follow the contact point would create or destroy energy (1-5% in
    oblique collisions of blocky particles). Where the geometry has changed materially (a
    contact sliding from an edge onto a face), the current radius r_now differs from the
    held one by more than RADIUS_REFRESH_FACTOR, and it is taken instead."""
    held = state[row, 3]
    if held > 0.0 and r_now <= RADIUS_REFRESH_FACTOR * held and held <= RADIUS_REFRESH_FACTOR * r_now:
        return held, 0
    state[row, 3] = r_now
    return r_now, 1 if held > 0.0 else 0


# --- applying the contact forces ------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def _point_velocity(v, omega, i, ax, ay, az):
    """Velocity (m/s) of the material point at lever arm a of row i: v + omega x a."""
    return (v[i, 0] + omega[i, 1] * az - omega[i, 2] * ay,
            v[i, 1] + omega[i, 2] * ax - omega[i, 0] * az,
            v[i, 2] + omega[i, 0] * ay - omega[i, 1] * ax)  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _contact_force(nx, ny, nz, overlap, rvx, rvy, rvz, r_eff, e_eff, g_eff, m_eff, beta, mu, springs, row, dt, model,
                   hooke_velocity):  # fmt: skip
    """Force (N) on body j of one contact: damped normal force (``model``) plus the
    Mindlin tangential spring with damping and Coulomb's limit. (rvx, rvy, rvz) is the
    velocity of j's contact point relative to i's (m/s); springs[row, :3] the tangential
    spring (m, relative displacement of j), updated in place (rows, not views, keep the
    loop free of reference counting). Returns (fx, fy, fz, F_normal)."""
    vn = rvx * nx + rvy * ny + rvz * nz
    fn, contact_scale = normal_force(model, overlap, -vn, r_eff, e_eff, m_eff, beta, hooke_velocity)
    fx, fy, fz = fn * nx, fn * ny, fn * nz
    if mu <= 0.0:
        springs[row, 0] = 0.0
        springs[row, 1] = 0.0
        springs[row, 2] = 0.0
        return fx, fy, fz, fn
    tx, ty, tz = rvx - vn * nx, rvy - vn * ny, rvz - vn * nz  # tangential relative velocity
    # the spring, turned into the current tangent plane with its length kept, then stretched
    sx, sy, sz = springs[row, 0], springs[row, 1], springs[row, 2]
    old = math.sqrt(sx * sx + sy * sy + sz * sz)
    sn = sx * nx + sy * ny + sz * nz
    sx, sy, sz = sx - sn * nx, sy - sn * ny, sz - sn * nz
    new = math.sqrt(sx * sx + sy * sy + sz * sz)
    if new > 0.0:
        sx, sy, sz = sx * (old / new), sy * (old / new), sz * (old / new)
    sx, sy, sz = sx + tx * dt, sy + ty * dt, sz + tz * dt
    kt = 8.0 * g_eff * contact_scale
    gamma_t = (2.0 * SQRT_5_6 if model == NORMAL_HERTZ else 2.0) * (-beta) * math.sqrt(kt * m_eff)
    ftx, fty, ftz = -kt * sx - gamma_t * tx, -kt * sy - gamma_t * ty, -kt * sz - gamma_t * tz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    limit = mu * fn
    if ft > limit:  # sliding: cap at mu F_n and reset the spring to match (as LIGGGHTS)
        scale = limit / ft
        ftx, fty, ftz = ftx * scale, fty * scale, ftz * scale
        if kt > 0.0:
            sx, sy, sz = -(ftx + gamma_t * tx) / kt, -(fty + gamma_t * ty) / kt, -(ftz + gamma_t * tz) / kt
    springs[row, 0] = sx
    springs[row, 1] = sy
    springs[row, 2] = sz
    return fx + ftx, fy + fty, fz + ftz, fn


@njit(cache=True, error_model="numpy", inline="always")
def _add_force_and_torque(f, torque, i, sign, fx, fy, fz, ax, ay, az):
    f[i, 0] += sign * fx
    f[i, 1] += sign * fy
    f[i, 2] += sign * fz
    torque[i, 0] += sign * (ay * fz - az * fy)
    torque[i, 1] += sign * (az * fx - ax * fz)
    torque[i, 2] += sign * (ax * fy - ay * fx)


@njit(cache=True, error_model="numpy", inline="always")
def _rolling_couple(wx, wy, wz, magnitude):
    """Rolling resistance, constant directional torque (LIGGGHTS' rolling_friction cdt):
    the couple (N m) of ``magnitude`` = mu_r F_n R* along the relative angular velocity
    w = omega_i - omega_j (zero when w = 0); it acts as -m on i and +m on j."""
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    return magnitude * wx / w, magnitude * wy / w, magnitude * wz / w


@njit(cache=True, error_model="numpy", inline="always")
def _one_contact(k, rows_i, rows_j, pair, overlap, normal, point, x, v, omega, q, semi_axes, blockiness, mass,
                 r_volume, material, e_star, g_star, beta, friction, rolling, radius_mode, normal_model,
                 hooke_velocity, springs, dt, step, keys):  # fmt: skip
    """Contact k: (force on j (N), torque on i, torque on j (N m), normal force (N),
    1 if the held radius was refreshed). Updates the contact's spring and radius."""
    i = rows_i[k]
    j = rows_j[k]
    nx, ny, nz = normal[k, 0], normal[k, 1], normal[k, 2]
    si = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
    sj = (semi_axes[j, 0], semi_axes[j, 1], semi_axes[j, 2], blockiness[j, 0], blockiness[j, 1])
    aix, aiy, aiz = point[k, 0] - x[i, 0], point[k, 1] - x[i, 1], point[k, 2] - x[i, 2]
    ajx, ajy, ajz = point[k, 0] - x[j, 0], point[k, 1] - x[j, 1], point[k, 2] - x[j, 2]
    vix, viy, viz = _point_velocity(v, omega, i, aix, aiy, aiz)
    vjx, vjy, vjz = _point_velocity(v, omega, j, ajx, ajy, ajz)
    mi, mj = material[i], material[j]
    row = pair[k]
    r_eff, refresh = springs[row, 3], 0
    if _radius_due(springs, row, step, keys):
        ri = _row_radius(q, i, si, nx, ny, nz, r_volume, radius_mode)
        rj = _row_radius(q, j, sj, -nx, -ny, -nz, r_volume, radius_mode)
        r_eff, refresh = _held_radius(springs, row, ri * rj / (ri + rj))
    fx, fy, fz, fn = _contact_force(nx, ny, nz, overlap[k], vjx - vix, vjy - viy, vjz - viz, r_eff, e_star[mi, mj],
                                    g_star[mi, mj], mass[i] * mass[j] / (mass[i] + mass[j]), beta[mi, mj],
                                    friction[mi, mj], springs, row, dt, normal_model, hooke_velocity)  # fmt: skip
    mx, my, mz = 0.0, 0.0, 0.0
    if rolling[mi, mj] > 0.0:
        mx, my, mz = _rolling_couple(omega[i, 0] - omega[j, 0], omega[i, 1] - omega[j, 1], omega[i, 2] - omega[j, 2],
                                     rolling[mi, mj] * fn * r_eff)  # fmt: skip
    return (fx, fy, fz, -(aiy * fz - aiz * fy) - mx, -(aiz * fx - aix * fz) - my, -(aix * fy - aiy * fx) - mz,
            ajy * fz - ajz * fy + mx, ajz * fx - ajx * fz + my, ajx * fy - ajy * fx + mz, fn, refresh)  # fmt: skip


def _pair_forces(rows_i, rows_j, pair, overlap, normal, point, x, v, omega, q, semi_axes, blockiness, mass, r_volume,
                 material, e_star, g_star, beta, friction, rolling, radius_mode, normal_model, hooke_velocity, springs,
                 dt, step, keys, buf, force_out, refreshed):  # fmt: skip
    """Contact force of each particle-particle contact k (in parallel: each writes only its
    own rows): buf[pair[k]] = (F on j (N), torque on i, torque on j (N m)); force_out[k] =
    normal force (N); refreshed[k] = 1 where the held radius was refreshed. Then
    gather_forces adds them to the particles."""
    for k in prange(rows_i.shape[0]):
        r = _one_contact(k, rows_i, rows_j, pair, overlap, normal, point, x, v, omega, q, semi_axes, blockiness, mass,
                         r_volume, material, e_star, g_star, beta, friction, rolling, radius_mode, normal_model,
                         hooke_velocity, springs, dt, step, keys)  # fmt: skip
        row = pair[k]
        buf[row, 0] = r[0]
        buf[row, 1] = r[1]
        buf[row, 2] = r[2]
        buf[row, 3] = r[3]
        buf[row, 4] = r[4]
        buf[row, 5] = r[5]
        buf[row, 6] = r[6]
        buf[row, 7] = r[7]
        buf[row, 8] = r[8]
        force_out[k] = r[9]
        refreshed[k] = r[10]


pair_forces = kernel(_pair_forces)


def _gather_forces(n_rows, offsets, entries, touching, buf, f, torque):
    """Add each row's contact forces and torques (buf, per listed pair, see _pair_forces)
    in ascending pair order: a row is pair k's i (entry 2k: -F) or j (2k + 1: +F)."""
    for r in prange(n_rows):
        for e in range(offsets[r], offsets[r + 1]):
            k = entries[e] >> 1
            if not touching[k]:
                continue
            if entries[e] & 1:
                f[r, 0] += buf[k, 0]
                f[r, 1] += buf[k, 1]
                f[r, 2] += buf[k, 2]
                torque[r, 0] += buf[k, 6]
                torque[r, 1] += buf[k, 7]
                torque[r, 2] += buf[k, 8]
            else:
                f[r, 0] -= buf[k, 0]
                f[r, 1] -= buf[k, 1]
                f[r, 2] -= buf[k, 2]
                torque[r, 0] += buf[k, 3]
                torque[r, 1] += buf[k, 4]
                torque[r, 2] += buf[k, 5]


gather_forces = kernel(_gather_forces)


#: the least 1 + c r in a wall contact's effective radius r / sqrt(1 + c r) (c = -1/R in a
#: drum): a blocky particle's Gaussian radius at a face can exceed the drum's radius
MIN_WALL_CURVATURE_FACTOR = 0.25


@njit(cache=True, error_model="numpy")
def apply_wall_forces(particle, wall, overlap, normal, point, x, v, omega, q, semi_axes, blockiness, mass,
                      r_volume, material, wall_motion, wall_material, e_star, g_star, beta, friction, rolling,
                      radius_mode, normal_model, hooke_velocity, springs, dt, step, keys, f, torque, force_out,
                      loads):  # fmt: skip
    """Contact force of each particle-wall contact k (normal: particle -> wall; the wall is
    rigid). wall_motion[w] = (velocity u (m/s), angular velocity w (rad/s), the point c it
    turns about (m), its curvature (1/m): 0 flat, +1/R convex (outside a cylinder), -1/R
    concave (inside), the reference point of its torque (m)): its surface moves at
    u + w x (P - c) at the contact point P. The effective radius combines the particle's r
    with the wall's curvature k as Hertz's equivalent radius, the geometric mean of the two
    principal relative radii: r / sqrt(1 + k r) (Johnson, Contact Mechanics, 1985, 4.2).
    springs[k] is contact k's state, as in _pair_forces; force_out[k] the normal force (N);
    loads[w] += (force on the wall (N), torque on it about its reference point (N m)).
    Returns the number of held radii refreshed."""
    refreshes = 0
    for k in range(particle.shape[0]):
        i = particle[k]
        w = wall[k]
        nx, ny, nz = normal[k, 0], normal[k, 1], normal[k, 2]
        si = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
        r_eff, refreshed = springs[k, 3], 0
        if _radius_due(springs, k, step, keys):
            r_particle = _row_radius(q, i, si, nx, ny, nz, r_volume, radius_mode)
            # (a drum: the particle's radius can exceed the drum's along the axis, where the relative curvature
            # is the particle's alone; the factor is kept >= MIN_WALL_CURVATURE_FACTOR, so r_eff <= 2 r)
            factor = max(1.0 + wall_motion[w, 9] * r_particle, MIN_WALL_CURVATURE_FACTOR)
            r_eff, refreshed = _held_radius(springs, k, r_particle / math.sqrt(factor))
        refreshes += refreshed
        px, py, pz = point[k, 0], point[k, 1], point[k, 2]
        aix, aiy, aiz = px - x[i, 0], py - x[i, 1], pz - x[i, 2]
        vix, viy, viz = _point_velocity(v, omega, i, aix, aiy, aiz)
        wm = wall_motion[w]
        cx, cy, cz = px - wm[6], py - wm[7], pz - wm[8]  # the wall's surface velocity there: u + w x (P - c)
        uwx = wm[0] + wm[4] * cz - wm[5] * cy
        uwy = wm[1] + wm[5] * cx - wm[3] * cz
        uwz = wm[2] + wm[3] * cy - wm[4] * cx
        mi, mw = material[i], wall_material[w]
        fx, fy, fz, fn = _contact_force(nx, ny, nz, overlap[k], uwx - vix, uwy - viy, uwz - viz, r_eff,
                                        e_star[mi, mw], g_star[mi, mw], mass[i], beta[mi, mw], friction[mi, mw],
                                        springs, k, dt, normal_model, hooke_velocity)  # fmt: skip
        force_out[k] = fn
        _add_force_and_torque(f, torque, i, -1.0, fx, fy, fz, aix, aiy, aiz)
        mx, my, mz = 0.0, 0.0, 0.0
        if rolling[mi, mw] > 0.0:
            mx, my, mz = _rolling_couple(omega[i, 0] - wm[3], omega[i, 1] - wm[4], omega[i, 2] - wm[5],
                                         rolling[mi, mw] * fn * r_eff)  # fmt: skip
            torque[i, 0] -= mx
            torque[i, 1] -= my
            torque[i, 2] -= mz
        rx, ry, rz = px - wm[10], py - wm[11], pz - wm[12]
        loads[w, 0] += fx
        loads[w, 1] += fy
        loads[w, 2] += fz
        loads[w, 3] += ry * fz - rz * fy + mx
        loads[w, 4] += rz * fx - rx * fz + my
        loads[w, 5] += rx * fy - ry * fx + mz
    return refreshes


def rayleigh_time(radius: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time (s), the time a Rayleigh surface wave needs to cross a particle:
    pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (Li, Xu & Thornton, Powder Technol. 160, 219,
    2005). The usual DEM rule keeps dt below 10-20% of it."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def effective_shear_modulus(e_i: float, nu_i: float, e_j: float, nu_j: float) -> float:
    """G* (Pa): 1/G* = (2 - nu_i)/G_i + (2 - nu_j)/G_j, G = E / (2 (1 + nu)) (Mindlin)."""
    g_i, g_j = e_i / (2.0 * (1.0 + nu_i)), e_j / (2.0 * (1.0 + nu_j))
    return 1.0 / ((2.0 - nu_i) / g_i + (2.0 - nu_j) / g_j)


__all__ = [
    "pair_forces",
    "gather_forces",
    "effective_shear_modulus",
    "apply_wall_forces",
    "damping_beta",
    "effective_modulus",
    "hertz_normal_force",
    "hertz_reference",
    "hooke_stiffness",
    "normal_force",
    "rayleigh_time",
    "surface_radius",
]
