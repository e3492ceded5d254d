"""The contact force loops, generic over the contact law (sqdem.contact.laws): the pair
loop (in parallel, each contact writing only its own row, then gathered per particle in
pair order, so results do not depend on the thread count) and the wall loop (in parallel
over the contacts, then summed into the particles and each wall's loads in contact order,
serially).

Each loop is a kernel factory: ``pair_forces(law)`` and ``wall_forces(law)`` return the
loop compiled with ``law.evaluate`` bound in (sqdem._jit.specialise), once per law. The
kernels take named bundles, not long positional lists: :class:`Bodies` (the per-row
particle arrays), :class:`PairContacts` / :class:`WallContacts` (this step's contacts),
the material table (sqdem.materials.MaterialTable.table, read as laws.PairParams) and
:class:`StepContext`. Conventions (DESIGN.md §3): normal n from i to j (particle to wall),
the force on i is minus the force on j, torques use the lever arm from each centre to the
one contact point, so every pair conserves linear and angular momentum to round-off.
"""

from __future__ import annotations

import math
import sys
from collections import namedtuple
from functools import cache

import numpy as np
from numba import njit, prange

from .._jit import Kernel, kernel, specialise
from . import patch, radius
from .laws import STATE_RADIUS, STATE_SPRING, STATE_TWIST, Geometry, Motion, PairParams, hertz, pair_params
from .laws.compose import source_digest
from .laws.records import ROCKING_WIDTH, STATE_MODEL, STATE_PATCH_SCALE, STATE_ROCKING, STATE_WIDTH
from .narrow import WARM_NONE, WARM_NORMAL, sphere_contact
from .pairloop import COUNT_NAMES
from .patch import (
    EMPTY_PATCH,
    MODEL_NONE,
    MODEL_PATCH,
    MODEL_POINT,
    NO_PATCH,
    PATCH,
    equivalent_contact,
    patch_damping,
    patch_inertia,
)
from .radius import held_radius, radius_due, row_radius, wall_radius
from .slots import (
    DETECT_CHUNKS,
    LOAD_FORCE,
    LOAD_MOMENT,
    RECORD_FORCE,
    RECORD_NORMAL,
    RECORD_OVERLAP,
    RECORD_POINT,
    chunk_run,
    put,
)

#: columns of a wall's motion record (written by walls.WallSet, read by the wall loop): the
#: velocity u (m/s), the angular velocity w (rad/s), the point c it turns about (m), its curvature
#: (1/m: 0 flat, +1/R convex, -1/R concave), the reference point of its torque (m) and a
#: cylinder's unit axis (its axis point: c)
MOTION_VELOCITY = 0
MOTION_ANGULAR_VELOCITY = 3
MOTION_CENTRE = 6
MOTION_CURVATURE = 9
MOTION_TORQUE_POINT = 10
MOTION_AXIS = 13
MOTION_WIDTH = 16


#: per-row particle arrays (locals then ghosts): centres (m), velocities (m/s), angular
#: velocities (rad/s, world), orientations, semi-axes (m), blockiness, masses (kg),
#: volume-equivalent radii (m), material indices, principal moments of inertia (kg m^2, body),
#: ids (the same on every rank: what a pair decides between its two bodies must not depend
#: on which is listed first, nor on which rank lists it)
Bodies = namedtuple("Bodies", ["x", "v", "omega", "q", "semi_axes", "blockiness", "mass", "r_volume", "material",
                               "inertia", "ids"])  # fmt: skip
#: this step's touching pairs: the pair list's rows (pairs_i, pairs_j) and, for the contact
#: table's first m slots (contact.slots), each contact's pair index (its state row). (The
#: table's records and loads, which the loop writes, are arguments of their own: written
#: through a record's fields, Numba 0.68's threaded variant dropped the writes.)
PairContacts = namedtuple("PairContacts", ["pairs_i", "pairs_j", "pair"])
#: this step's wall contacts: particle rows, wall indices, overlap (m), normal (particle ->
#: wall), point (m), the surface a face meets there as a patch (contact.patch: PLANE_WALL,
#: CYLINDER_WALL, or NO_SURFACE: the point model's contact); each wall's motion record
#: (MOTION_*) and material index
WallContacts = namedtuple("WallContacts", ["particle", "wall", "overlap", "normal", "point", "surface", "motion",
                                           "material"])  # fmt: skip
#: the spring's time step dt (s; 0 for the forces of the current state), the step (staggers
#: the radius checks), each contact's key (contact.history.pair_keys) and the radius mode
StepContext = namedtuple("StepContext", ["dt", "step", "keys", "radius_mode"])


@njit(cache=True, error_model="numpy", inline="always")
def _point_velocity(v, omega, i, ax, ay, az):
    """Velocity (m/s) of the material point at lever arm a of row i: v + omega x a."""
    return (v[i, 0] + omega[i, 1] * az - omega[i, 2] * ay,
            v[i, 1] + omega[i, 2] * ax - omega[i, 0] * az,
            v[i, 2] + omega[i, 0] * ay - omega[i, 1] * ax)  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _shape(b, i):
    """Row i's shape (a, b, c, e1, e2) as a tuple."""
    return (b.semi_axes[i, 0], b.semi_axes[i, 1], b.semi_axes[i, 2], b.blockiness[i, 0], b.blockiness[i, 1])


def evaluate(geometry, motion, params, state, row, dt):  # placeholder, bound by pair_forces / wall_forces
    raise NotImplementedError


#: what a contact's evaluation reports (flags, summed into the statistics): its held radius was
#: refreshed (radius_refreshes), it switched between the point model and the patch (model_switches)
REPORT_RADIUS_REFRESHED = 1
REPORT_MODEL_SWITCHED = 2


@njit(cache=True, error_model="numpy", inline="always")
def _hold_model(state, row, patched):
    """Record the model contact ``row`` is this step (from pair_patch / wall_patch's
    finding): REPORT_MODEL_SWITCHED where it held the other one (a new contact holds none)."""
    held = state[row, STATE_MODEL]
    now = MODEL_POINT if patched == NO_PATCH else MODEL_PATCH
    state[row, STATE_MODEL] = now
    return REPORT_MODEL_SWITCHED if held != MODEL_NONE and held != now else 0


@njit(cache=True, error_model="numpy", inline="always")
def _empty_patch(state, row):
    """An empty patch (no sample of the grid inside: contact.patch.EMPTY_PATCH) has no
    force, and keeps no state but its model and its energy's scale."""
    for col in range(STATE_WIDTH):
        if col != STATE_MODEL and col != STATE_PATCH_SCALE:
            state[row, col] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _patch_scale(state, row, held, energy, overlap, params, force, delta_eq, m_eff, dt):
    """The factor s on a patch's elastic energy U (J), as on its materials' moduli (the
    contact acts as a patch of moduli s E*, s G*). s = 1, but where a point contact (held:
    its model before this step) becomes a patch (a block rolled back onto its face), s is
    the point model's energy 8/15 E* sqrt(R) delta^(5/2) there (its held radius R (m),
    overlap delta (m)) over U: the switch then neither creates nor destroys energy (the two
    models' energies differ by factors of 0.5-5 at the same poses, docs/algorithms.md, "Held
    model"). s then returns to 1 at the rate the contact's damping settles its vibration,
    (damping ratio) x (its normal angular frequency sqrt(1.5 s |F| / (delta_eq m*)), F (N)
    the unscaled force, delta_eq (m), m* (kg)), over the steps of dt (s): held for an
    elastic contact, whose energy it keeps; gone in a few vibrations of a damped one, whose
    stiffness is then the patch's (the energy it adds or takes is then the damping's to
    take)."""
    if held == MODEL_POINT and state[row, STATE_RADIUS] > 0.0 and energy > 0.0:
        point = 8.0 / 15.0 * params.e_star * math.sqrt(state[row, STATE_RADIUS]) * overlap**2.5
        state[row, STATE_PATCH_SCALE] = point / energy
    elif not state[row, STATE_PATCH_SCALE] > 0.0:
        state[row, STATE_PATCH_SCALE] = 1.0
    scale = state[row, STATE_PATCH_SCALE]
    if scale != 1.0:  # (the frequency's square root only where there is a scale to relax)
        decay = 0.5 * hertz.damping_factor(params.beta) * math.sqrt(1.5 * scale * force / (delta_eq * m_eff)) * dt
        if decay > 0.0:
            state[row, STATE_PATCH_SCALE] = 1.0 + (scale - 1.0) * math.exp(-decay)
    return scale


@njit(cache=True, error_model="numpy", inline="always")
def _scaled(params, scale):
    """A pair's parameters with its moduli E*, G* times scale (_patch_scale)."""
    return PairParams(scale * params.e_star, scale * params.g_star, params.beta, params.friction,
                      params.rolling_friction, params.hooke_velocity, params.cohesion_energy_density)  # fmt: skip


def _one_contact(k, c, rec, loads, b, table, ctx, state):
    """Pair contact k (record rec[k]): loads[k] = (force on j (N), the law's moment on j
    (N m)), rec[k, RECORD_FORCE] = the normal force (N); updates the contact's state row;
    returns its REPORT_* flags. A patch (the patch model's face contact, contact.patch)
    replaces the record's point and normal by the patch's centre and normal."""
    row = c.pair[k]
    i = c.pairs_i[row]
    j = c.pairs_j[row]
    nx, ny, nz = rec[k, RECORD_NORMAL], rec[k, RECORD_NORMAL + 1], rec[k, RECORD_NORMAL + 2]
    px, py, pz = rec[k, RECORD_POINT], rec[k, RECORD_POINT + 1], rec[k, RECORD_POINT + 2]
    x, v, omega = b.x, b.v, b.omega
    params = pair_params(table, b.material[i], b.material[j])
    held = state[row, STATE_MODEL]
    patched, fex, fey, fez, px, py, pz, mex, mey, mez, overlap, energy = pair_patch(
        b.x, b.q, b.semi_axes, b.blockiness, b.ids, i, j, nx, ny, nz, px, py, pz, rec[k, RECORD_OVERLAP],
        params.e_star, held)  # fmt: skip
    refresh = _hold_model(state, row, patched)
    if patched == EMPTY_PATCH:
        _empty_patch(state, row)
        _put_load(loads, k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        rec[k, RECORD_FORCE] = 0.0
        return refresh
    mi, mj = b.mass[i], b.mass[j]
    m_eff = mi * mj / (mi + mj)
    if patched == PATCH:
        scale = _patch_scale(state, row, held, energy, rec[k, RECORD_OVERLAP], params,
                             math.sqrt(fex * fex + fey * fey + fez * fez), overlap, m_eff, ctx.dt)  # fmt: skip
        params = _scaled(params, scale)
        fex, fey, fez, mex, mey, mez = scale * fex, scale * fey, scale * fez, scale * mex, scale * mey, scale * mez
        nx, ny, nz, _, r_eff = equivalent_contact(fex, fey, fez, overlap, params.e_star)
        r_rolling = b.r_volume[i] * b.r_volume[j] / (b.r_volume[i] + b.r_volume[j])
        _patch_spring(state, row, r_eff, overlap)
        _put_point(rec, k, nx, ny, nz, px, py, pz)
    else:
        overlap, r_eff = rec[k, RECORD_OVERLAP], state[row, STATE_RADIUS]
        if radius_due(state, row, ctx.step, ctx.keys):
            ri = row_radius(b.q, i, _shape(b, i), nx, ny, nz, b.r_volume, ctx.radius_mode)
            rj = row_radius(b.q, j, _shape(b, j), -nx, -ny, -nz, b.r_volume, ctx.radius_mode)
            r_eff, refreshed = held_radius(state, row, ri * rj / (ri + rj))
            refresh += refreshed * REPORT_RADIUS_REFRESHED
        r_rolling = r_eff
    vix, viy, viz = _point_velocity(v, omega, i, px - x[i, 0], py - x[i, 1], pz - x[i, 2])
    vjx, vjy, vjz = _point_velocity(v, omega, j, px - x[j, 0], py - x[j, 1], pz - x[j, 2])
    geometry = Geometry(overlap, nx, ny, nz, r_eff, m_eff, r_rolling)
    motion = Motion(vjx - vix, vjy - viy, vjz - viz, omega[i, 0] - omega[j, 0], omega[i, 1] - omega[j, 1],
                    omega[i, 2] - omega[j, 2])  # fmt: skip
    fx, fy, fz, mx, my, mz, fn = evaluate(geometry, motion, params, state, row, ctx.dt)
    if patched == PATCH:
        ti, tj = _patch_inertia(b, i, nx, ny, nz, px, py, pz), _patch_inertia(b, j, nx, ny, nz, px, py, pz)
        inertia = (_reduced(ti[0], tj[0]), _reduced(ti[1], tj[1]))
        mx, my, mz = _patch_moment(mx, my, mz, fn, mex, mey, mez, inertia, geometry, motion, params, state, row, ctx.dt)
    else:
        _forget_patch(state, row)
    _put_load(loads, k, fx, fy, fz, mx, my, mz)
    rec[k, RECORD_FORCE] = fn
    return refresh


@njit(cache=True, error_model="numpy", inline="always")
def _put_load(loads, k, fx, fy, fz, mx, my, mz):
    loads[k, LOAD_FORCE] = fx
    loads[k, LOAD_FORCE + 1] = fy
    loads[k, LOAD_FORCE + 2] = fz
    loads[k, LOAD_MOMENT] = mx
    loads[k, LOAD_MOMENT + 1] = my
    loads[k, LOAD_MOMENT + 2] = mz


@njit(cache=True, error_model="numpy", inline="always")
def _patch_moment(mx, my, mz, fn, mex, mey, mez, inertia, geometry, motion, params, state, row, dt):
    """The law's moment (N m, on j) plus a patch's, while the contact pushes: the elastic
    pressure's moment about the centre, the damping of its rocking and its twist's spring
    and damping (contact.patch.patch_damping; inertia: the pair's tilting and twisting
    inertia about the patch, kg m^2; the twist spring's moment in the state's STATE_TWIST
    and the rocking record in its STATE_ROCKING columns, advanced by dt (s))."""
    if not fn > 0.0:
        _forget_patch(state, row)
        return mx, my, mz
    a_eq = math.sqrt(geometry.r_eff * geometry.overlap)
    dx, dy, dz, twist = patch_damping(
        hertz.damping_factor(params.beta), a_eq, params.e_star, params.g_star, params.friction, fn, inertia[0],
        inertia[1], state[row, STATE_TWIST], state[row, STATE_ROCKING:STATE_ROCKING + ROCKING_WIDTH], dt,
        geometry.nx, geometry.ny, geometry.nz, motion.wx, motion.wy, motion.wz)  # fmt: skip
    state[row, STATE_TWIST] = twist
    return mx + mex + dx, my + mey + dy, mz + mez + dz


@njit(cache=True, error_model="numpy", inline="always")
def _forget_patch(state, row):
    """A contact that is not a patch (or no longer pushes) keeps no twist spring and no
    rocking record: a patch it becomes again starts both afresh."""
    state[row, STATE_TWIST] = 0.0
    state[row, STATE_ROCKING:STATE_ROCKING + ROCKING_WIDTH] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _patch_inertia(b, i, nx, ny, nz, px, py, pz):
    """Row i's tilting and twisting inertia (kg m^2) about the patch centre p (contact.patch.patch_inertia)."""
    return patch_inertia((b.q[i, 0], b.q[i, 1], b.q[i, 2], b.q[i, 3]),
                         (b.inertia[i, 0], b.inertia[i, 1], b.inertia[i, 2]), b.mass[i], nx, ny, nz,
                         px - b.x[i, 0], py - b.x[i, 1], pz - b.x[i, 2])  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _reduced(a, b):
    return a * b / (a + b)


@njit(cache=True, error_model="numpy", inline="always")
def _patch_spring(state, row, r_eff, overlap):
    """A patch's tangential spring is incremental (Mindlin and Deresiewicz): its stiffness
    8 G* a follows the patch's radius a, and a change of a leaves the spring's force as it
    was (the spring is rescaled by a_before / a), so that a patch breathing with a rocking
    block does not pump energy through a loaded spring. a is kept in the held radius's
    column, negated: a point contact taking the contact over takes a fresh radius."""
    a = math.sqrt(r_eff * overlap)
    before = -state[row, STATE_RADIUS]
    if before > 0.0:
        ratio = before / a
        state[row, STATE_SPRING] *= ratio
        state[row, STATE_SPRING + 1] *= ratio
        state[row, STATE_SPRING + 2] *= ratio
    state[row, STATE_RADIUS] = -a


@njit(cache=True, error_model="numpy", inline="always")
def _put_point(rec, k, nx, ny, nz, px, py, pz):
    rec[k, RECORD_NORMAL] = nx
    rec[k, RECORD_NORMAL + 1] = ny
    rec[k, RECORD_NORMAL + 2] = nz
    rec[k, RECORD_POINT] = px
    rec[k, RECORD_POINT + 1] = py
    rec[k, RECORD_POINT + 2] = pz


def _pair_forces(contacts, records, loads, bodies, table, ctx, state, refreshed):
    """Contact force of each particle-particle contact k (in parallel: each writes only its
    own slot): loads[k] = (F on j (N), the law's moment M on j (N m)); records[k,
    RECORD_FORCE] = the normal force (N); refreshed[k] = its REPORT_* flags (held radius
    refreshed, model switched); state rows (laws.STATE_*) by pair. Then gather_forces adds them to the
    particles (torques from the contact point: on j (p - x_j) x F + M, on i the opposite
    of (p - x_i) x F + M)."""
    for k in prange(contacts.pair.shape[0]):
        refreshed[k] = one_contact(k, contacts, records, loads, bodies, table, ctx, state)


def one_contact(k, c, rec, loads, b, table, ctx, state):  # placeholder, bound by pair_forces
    raise NotImplementedError


def pair_patch(x, q, semi_axes, blockiness, ids, i, j, nx, ny, nz, rx, ry, rz, overlap, e_star, held):
    # placeholder, bound by the model
    raise NotImplementedError


def wall_patch(x, q, semi_axes, blockiness, i, nx, ny, nz, rx, ry, rz, overlap, e_star, held, surface, centre, axis,
               curvature):  # placeholder, as pair_patch  # fmt: skip
    raise NotImplementedError


@cache
def pair_forces(law) -> Kernel:
    """The pair loop of ``law`` (a laws.ContactLaw); call ``pair_forces(law)(n, contacts,
    records, loads, bodies, table, ctx, state, refreshed)``."""
    return Kernel(_pair_forces, _kernel_tag(law), one_contact=_one_contact_of(law))


@cache
def _one_contact_of(law):
    """_one_contact with ``law.evaluate`` bound in (one compiled copy per law, shared by the
    pair loop and the sphere loop)."""
    return specialise(_one_contact, _kernel_tag(law), inline="always", evaluate=law.evaluate, **_model(law))


def _model(law) -> dict:
    """The contact model's functions a loop is specialised on (contact.patch)."""
    if law.model == "patch":
        return {"pair_patch": patch.pair_patch, "wall_patch": patch.wall_patch}
    return {"pair_patch": patch.no_pair_patch, "wall_patch": patch.no_wall_patch}


_COUNT_CONTACTS, _COUNT_REJECTED = COUNT_NAMES.index("contacts"), COUNT_NAMES.index("rejected_bounding_sphere")
_COUNT_MADE, _COUNT_BROKEN = COUNT_NAMES.index("contacts_made"), COUNT_NAMES.index("contacts_broken")


def _sphere_pairs(pairs_i, pairs_j, bodies, table, ctx, state, valid, counts, refreshes, records, slot_pair, slot_base,
                  fill, resume, slot_of, loads):  # fmt: skip
    """Detection and contact force of sphere pairs in one pass over the pair list (every
    particle a sphere: semi_axes[:, 0] is the radius). The pairs are worked through as in
    contact.pairloop.detect_pairs (its chunks, its runs of slots of the contact table,
    resumed when full; its statistics counts and kinds of warm start valid[k]: WARM_NORMAL
    while touching), and each contact's force as in _pair_forces, straight after its
    detection, with the same arithmetic (so results are bit-identical to the two passes).
    state: the law's state rows by pair (zeroed when apart); refreshes[c]: the held radii
    refreshed in chunk c. No warm-start directions are kept (spheres need none)."""
    n = pairs_i.shape[0]
    x, semi = bodies.x, bodies.semi_axes
    contacts = PairContacts(pairs_i, pairs_j, slot_pair)
    for c in prange(DETECT_CHUNKS):
        record = np.empty(13)
        first, end, base, capacity, filled = chunk_run(n, c, slot_base, fill, resume)
        stop, refreshed = end, 0
        for k in range(first, end):
            if filled == capacity:  # the run is full: resume here in a larger one
                stop = k
                break
            i = pairs_i[k]
            j = pairs_j[k]
            hit, rejected = sphere_contact((x[i, 0], x[i, 1], x[i, 2]), (x[j, 0], x[j, 1], x[j, 2]), semi[i, 0],
                                           semi[j, 0], record)  # fmt: skip
            was_touching = valid[k] == WARM_NORMAL
            if hit:
                slot = put(records, slot_pair, slot_of, base, filled, k, record)
                filled += 1
                report = one_contact(slot, contacts, records, loads, bodies, table, ctx, state)
                refreshed += report & REPORT_RADIUS_REFRESHED  # (spheres have no faces: no model switches)
                valid[k] = WARM_NORMAL
                counts[c, _COUNT_CONTACTS] += 1
                counts[c, _COUNT_MADE] += not was_touching
            else:
                slot_of[k] = -1
                for col in range(state.shape[1]):
                    state[k, col] = 0.0  # a pair that separates forgets its contact state
                valid[k] = WARM_NONE
                counts[c, _COUNT_REJECTED] += rejected
                counts[c, _COUNT_BROKEN] += was_touching
        fill[c] = filled
        resume[c] = stop
        refreshes[c] += refreshed


@cache
def sphere_pairs(law) -> Kernel:
    """The one-pass sphere loop of ``law``; call ``sphere_pairs(law)(n, pairs_i, pairs_j,
    bodies, table, ctx, state, valid, counts, refreshes, *slots.arrays(), slots.loads)``."""
    return Kernel(_sphere_pairs, _kernel_tag(law), one_contact=_one_contact_of(law))


def _gather_forces(n_rows, offsets, entries, slot_of, records, loads, x, f, torque):
    """Add each row's contact forces and torques in ascending pair order (so the sums do not
    depend on the thread count): a row is pair k's i (entry 2k: -F) or j (2k + 1: +F), pair
    k's contact is slot slot_of[k] (-1: none) of the contact table (records, loads)."""
    for r in prange(n_rows):
        for e in range(offsets[r], offsets[r + 1]):
            s = slot_of[entries[e] >> 1]
            if s < 0:
                continue
            fx, fy, fz = loads[s, LOAD_FORCE], loads[s, LOAD_FORCE + 1], loads[s, LOAD_FORCE + 2]
            ax = records[s, RECORD_POINT] - x[r, 0]
            ay = records[s, RECORD_POINT + 1] - x[r, 1]
            az = records[s, RECORD_POINT + 2] - x[r, 2]
            tx = ay * fz - az * fy + loads[s, LOAD_MOMENT]
            ty = az * fx - ax * fz + loads[s, LOAD_MOMENT + 1]
            tz = ax * fy - ay * fx + loads[s, LOAD_MOMENT + 2]
            if entries[e] & 1:
                f[r, 0] += fx
                f[r, 1] += fy
                f[r, 2] += fz
                torque[r, 0] += tx
                torque[r, 1] += ty
                torque[r, 2] += tz
            else:
                f[r, 0] -= fx
                f[r, 1] -= fy
                f[r, 2] -= fz
                torque[r, 0] -= tx
                torque[r, 1] -= ty
                torque[r, 2] -= tz


gather_forces = kernel(_gather_forces)


@njit(cache=True, error_model="numpy", inline="always")
def _add_force_and_torque(f, torque, i, sign, fx, fy, fz, ax, ay, az):
    f[i, 0] += sign * fx
    f[i, 1] += sign * fy
    f[i, 2] += sign * fz
    torque[i, 0] += sign * (ay * fz - az * fy)
    torque[i, 1] += sign * (az * fx - ax * fz)
    torque[i, 2] += sign * (ax * fy - ay * fx)


@njit(cache=True, error_model="numpy")
def _sum_wall_wrenches(contacts, x, motion_rows, wrench, f, torque, loads):
    """Add each wall contact's force and moment (wrench[k], on the wall) to its particle
    and its wall's loads, in contact order (serial: the sums do not depend on the threads)."""
    for k in range(contacts.particle.shape[0]):
        i, w = contacts.particle[k], contacts.wall[k]
        px, py, pz = contacts.point[k, 0], contacts.point[k, 1], contacts.point[k, 2]
        fx, fy, fz, mx, my, mz = wrench[k, 0], wrench[k, 1], wrench[k, 2], wrench[k, 3], wrench[k, 4], wrench[k, 5]
        _add_force_and_torque(f, torque, i, -1.0, fx, fy, fz, px - x[i, 0], py - x[i, 1], pz - x[i, 2])
        torque[i, 0] -= mx
        torque[i, 1] -= my
        torque[i, 2] -= mz
        t = MOTION_TORQUE_POINT
        rx, ry, rz = px - motion_rows[w, t], py - motion_rows[w, t + 1], pz - motion_rows[w, t + 2]
        loads[w, 0] += fx
        loads[w, 1] += fy
        loads[w, 2] += fz
        loads[w, 3] += ry * fz - rz * fy + mx
        loads[w, 4] += rz * fx - rx * fz + my
        loads[w, 5] += rx * fy - ry * fx + mz


def _one_wall_contact(k, contacts, bodies, table, ctx, state, force_out, wrench):
    """Wall contact k's force and moment (wrench[k], on the wall) and normal force
    (force_out[k]); returns its REPORT_* flags (see _wall_forces)."""
    x, v, omega, motion_rows = bodies.x, bodies.v, bodies.omega, contacts.motion
    i = contacts.particle[k]
    w = contacts.wall[k]
    nx, ny, nz = contacts.normal[k, 0], contacts.normal[k, 1], contacts.normal[k, 2]
    px, py, pz = contacts.point[k, 0], contacts.point[k, 1], contacts.point[k, 2]
    params = pair_params(table, bodies.material[i], contacts.material[w])
    wm = motion_rows[w]
    c, axis = MOTION_CENTRE, MOTION_AXIS
    held = state[k, STATE_MODEL]
    patched, fex, fey, fez, px, py, pz, mex, mey, mez, overlap, energy = wall_patch(
        bodies.x, bodies.q, bodies.semi_axes, bodies.blockiness, i, nx, ny, nz, px, py, pz, contacts.overlap[k],
        params.e_star, held, int(contacts.surface[k]), (wm[c], wm[c + 1], wm[c + 2]),
        (wm[axis], wm[axis + 1], wm[axis + 2]), wm[MOTION_CURVATURE])  # fmt: skip
    report = _hold_model(state, k, patched)
    if patched == EMPTY_PATCH:  # (as in _one_contact)
        _empty_patch(state, k)
        force_out[k] = 0.0
        for d in range(6):
            wrench[k, d] = 0.0
        return report
    if patched == PATCH:
        scale = _patch_scale(state, k, held, energy, contacts.overlap[k], params,
                             math.sqrt(fex * fex + fey * fey + fez * fez), overlap, bodies.mass[i], ctx.dt)  # fmt: skip
        params = _scaled(params, scale)
        fex, fey, fez, mex, mey, mez = scale * fex, scale * fey, scale * fez, scale * mex, scale * mey, scale * mez
        nx, ny, nz, _, r_eff = equivalent_contact(fex, fey, fez, overlap, params.e_star)
        r_rolling = bodies.r_volume[i]
        _patch_spring(state, k, r_eff, overlap)
        for d, value in enumerate((nx, ny, nz)):
            contacts.normal[k, d] = value
        for d, value in enumerate((px, py, pz)):
            contacts.point[k, d] = value
    else:
        overlap, r_eff = contacts.overlap[k], state[k, STATE_RADIUS]
        if radius_due(state, k, ctx.step, ctx.keys):
            r_particle = row_radius(bodies.q, i, _shape(bodies, i), nx, ny, nz, bodies.r_volume, ctx.radius_mode)
            r_eff, refreshed = held_radius(state, k, wall_radius(r_particle, motion_rows[w, MOTION_CURVATURE]))
            report += refreshed * REPORT_RADIUS_REFRESHED
        r_rolling = r_eff
    aix, aiy, aiz = px - x[i, 0], py - x[i, 1], pz - x[i, 2]
    vix, viy, viz = _point_velocity(v, omega, i, aix, aiy, aiz)
    u, a = MOTION_VELOCITY, MOTION_ANGULAR_VELOCITY
    cx, cy, cz = px - wm[c], py - wm[c + 1], pz - wm[c + 2]  # the wall's surface velocity there: u + w x (P - c)
    uwx = wm[u] + wm[a + 1] * cz - wm[a + 2] * cy
    uwy = wm[u + 1] + wm[a + 2] * cx - wm[a] * cz
    uwz = wm[u + 2] + wm[a] * cy - wm[a + 1] * cx
    geometry = Geometry(overlap, nx, ny, nz, r_eff, bodies.mass[i], r_rolling)
    motion = Motion(uwx - vix, uwy - viy, uwz - viz, omega[i, 0] - wm[a], omega[i, 1] - wm[a + 1],
                    omega[i, 2] - wm[a + 2])  # fmt: skip
    fx, fy, fz, mx, my, mz, fn = evaluate(geometry, motion, params, state, k, ctx.dt)
    if patched == PATCH:
        inertia = _patch_inertia(bodies, i, nx, ny, nz, px, py, pz)
        mx, my, mz = _patch_moment(mx, my, mz, fn, mex, mey, mez, inertia, geometry, motion, params, state, k,
                                   ctx.dt)  # fmt: skip
    else:
        _forget_patch(state, k)
    force_out[k] = fn
    for d, value in enumerate((fx, fy, fz, mx, my, mz)):
        wrench[k, d] = value
    return report


def _wall_forces(contacts, bodies, table, ctx, state, f, torque, force_out, loads, wrench):
    """Contact force of each particle-wall contact k (the wall is rigid: j; its surface
    moves at u + w x (P - c) at the contact point P, from its motion record). The
    effective radius combines the particle's with the wall's curvature (radius.wall_radius).
    state[k] is contact k's state (laws.STATE_*); force_out[k] the normal force (N);
    loads[w] += (force on the wall (N), torque on it about its reference point (N m)).
    Returns the numbers of held radii refreshed and of model switches. The contacts are worked out in parallel
    (wrench[k]: the force on the wall and the moment beyond the force's, N and N m), then
    summed into the particles and walls in contact order: the sums do not depend on the
    thread count. (The per-contact work is a function of its own, not written into the
    prange body: written there, Numba 0.68's parfor pass changed the patch branch's results,
    even on one thread; tests/test_run.py's serial-against-threaded test caught it.)"""
    refreshes = switches = 0
    for k in prange(contacts.particle.shape[0]):
        report = one_wall_contact(k, contacts, bodies, table, ctx, state, force_out, wrench)
        refreshes += report & REPORT_RADIUS_REFRESHED
        switches += (report & REPORT_MODEL_SWITCHED) // REPORT_MODEL_SWITCHED
    _sum_wall_wrenches(contacts, bodies.x, contacts.motion, wrench, f, torque, loads)
    return refreshes, switches


@cache
def wall_forces(law) -> Kernel:
    """The wall loop of ``law``; call ``wall_forces(law)(n, contacts, bodies, table, ctx,
    state, f, torque, force_out, loads, wrench)`` (n contacts; wrench: (n, 6) scratch)."""
    one = specialise(_one_wall_contact, _kernel_tag(law), evaluate=law.evaluate, **_model(law))
    return Kernel(_wall_forces, _kernel_tag(law), one_wall_contact=one)


def one_wall_contact(k, contacts, bodies, table, ctx, state, force_out, wrench):  # placeholder, bound by wall_forces
    raise NotImplementedError


def _kernel_tag(law) -> str:
    """The law's tag and a digest of this module's and its radius helpers' sources (see
    laws.ContactLaw.tag: these are compiled into the specialised loops too)."""
    return f"{law.tag}_{source_digest(sys.modules[__name__], radius, patch)}"
