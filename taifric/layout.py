"""Memory layout shared by the kernels and the Python side (one place for every index).

Per replica r the kernels keep a packed state vector ``y[r, slot, :]`` of length
D = 6 N + 5 and the tangential displacements ``xi[r, slot, :]`` of length C, in
NSLOT working slots (slot 0 is the state; the others are integrator scratch).

Particle i occupies y[6 i : 6 i + 6] = (x̃, y, v_x, v_y, θ, ω); x̃ is unwrapped (the
paper's x̃): the box wrap happens only inside the geometry functions. After the
particles come the wall block: X, V (= dX/dt), P (pulled end of the spring, ∫v dt),
∫F dt and ∫N dt since the start of the averaging window (integrated with the state,
so the averages are exactly as accurate as the trajectory).
"""

# components of one particle
PX, PY, PVX, PVY, PTH, POM = range(6)
PARTICLE_STRIDE = 6
# wall block, after 6 N particle components
WX, WV, WP, WIF, WIN = range(5)
WALL_BLOCK = 5

# slots
S_STATE, S_K1, S_K2, S_K3, S_K4, S_TMP, S_AUX, S_END = range(8)
NSLOT = 8

# regular-wall geometry geom[w, :]: period, radius, semicircles per box, reach of a lookup
G_PERIOD, G_RADIUS, G_COUNT, G_REACH = range(4)

# per-replica parameters params[r, :]
# P_NOISE, P_NOISE_SPIN: white-noise amplitudes σ, σ_ω (taifric.noise; 0 = no noise)
P_HEIGHT, P_FORCE, P_WALL_MASS, P_SPRING, P_K, P_ETA, P_KT, P_OFFSET, P_NOISE, P_NOISE_SPIN = range(10)
NPARAM = 10

# per-stage schedule sched[r, stage, :]
SCH_V, SCH_ETA_T = range(2)
# stage steps [stage, :]
ST_START, ST_WINDOW, ST_END = range(3)

# integer status ist[r, :]
# I_STOP_STEP: the step at whose end the guard stopped the replica (the stop time is
# I_STOP_STEP * dt)
I_STATUS, I_EVENTS, I_STAGE, I_EVENTS_TOTAL, I_STOP_STEP = range(5)
NIST = 5
#: steps are counted in int32 in ist (the kernels' step counters are int64)
MAX_STEPS = 2 ** 31 - 1
# STATUS_HISTORY: the register engine ran out of tangential-history entries for one disc and
# wall (taifric.history: sized so that it cannot happen while the lookup reach's margin holds)
STATUS_OK, STATUS_NONFINITE, STATUS_OVERLAP, STATUS_ESCAPED, STATUS_HISTORY = 0, 1, 2, 3, 4
STATUS_NAMES = {STATUS_OK: "ok", STATUS_NONFINITE: "non-finite state (NaN or Inf)",
                STATUS_OVERLAP: "overlap deeper than the limit",
                STATUS_ESCAPED: "a particle left the channel (y < 0 or y > h: tunnelled through a wall)",
                STATUS_HISTORY: "more wall contacts of one disc at once than its tangential-history entries"}
# float status fst[r, :]: the guard's stop value, the deepest overlap seen in the run
F_STOP_VALUE, F_DEEPEST = range(2)
NFST = 2

# accumulators acc[r, stage, :]: A_F .. A_FMIN; A_KX, A_KY: ∫ Σ m v_x² dt, ∫ Σ m v_y² dt over
# the window (kinetic temperature, taifric.noise.accumulate_kinetic); then x̃_i at the window
# start (N values), then V_i (N values). x̃ at the window start is kept after the stage ends, so a
# run resumed from a checkpoint and extended recomputes V from the same start.
A_F, A_N, A_FMAX, A_FMIN, A_KX, A_KY = range(6)
ACC_FIXED = 6


def acc_size(n_particles: int) -> int:
    return ACC_FIXED + 2 * n_particles


def acc_velocity(n_particles: int) -> int:
    """First column of V_i in acc[r, stage, :]."""
    return ACC_FIXED + n_particles

# recordable quantities, in the order of the kernel's column-offset array.
# contacts, contact_load (for pictures): per particle, the bodies it touches (walls'
# semicircles and particles, the contacts the force acts through) and Σ |f_n| over them,
# f_n from contact.normal_force (rhs.contact_tally; kernels_v1 the same law)
RECORDABLE = ("F", "N", "X", "wall_velocity", "pull", "energy",
              "position", "velocity", "angle", "spin", "gap", "contacts", "contact_load")
Q_F, Q_N, Q_X, Q_WV, Q_P, Q_E, Q_POS, Q_VEL, Q_ANG, Q_SPIN, Q_GAP, Q_CONTACTS, Q_LOAD = range(len(RECORDABLE))


def state_size(n_particles: int) -> int:
    return PARTICLE_STRIDE * n_particles + WALL_BLOCK


def n_pairs(n_particles: int) -> int:
    return n_particles * (n_particles - 1) // 2


def wall_slots(n_particles: int, max_semicircles: int) -> int:
    """Contact keys for particle-wall contacts: (particle, wall, semicircle, image parity)."""
    return n_particles * 2 * max_semicircles * 2


def contact_slots(n_particles: int, max_semicircles: int) -> int:
    return wall_slots(n_particles, max_semicircles) + max(1, n_pairs(n_particles))


def columns(quantity: str, n_particles: int) -> int:
    """Number of record columns a quantity takes."""
    n = n_particles
    return {"position": 2 * n, "velocity": 2 * n, "angle": n, "spin": n,
            "gap": max(0, n_pairs(n)), "contacts": n, "contact_load": n}.get(quantity, 1)
