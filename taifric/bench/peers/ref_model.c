/* Independent C reference for the whole contact model of docs/MODEL.md (not only N = 1).
 *
 * Written from docs/MODEL.md, not from taifric's kernels: N discs in a periodic box of length
 * L (x in [1, 1 + L), pair contacts by the minimum image), the two rough walls (lower
 * semicircles at (j, 0), upper at (j + s + X, h), radius r2, period 1), the upper wall
 * driven at X' = V, and per contact (docs/MODEL.md eqs. 1-4):
 *
 *   n = (x_i - x_j)/|x_i - x_j|, delta = r_i + r_j - |x_i - x_j|, t = (n_y, -n_x)
 *   f_n = K delta + eta (v_j - v_i).n                         (eq. 1; clamp: max(0, f_n))
 *   u_t = (v_j - v_i).t - r_i w_i - r_j w_j                   (walls: w = 0, v = (V, 0) up)
 *   f_t = K_t xi + eta_t u_t,  xi = int u_t dt since the contact began (reset when it ends)
 *   force on i: f_n n + f_t t (opposite on j); torques +a_i f_t on i and +a_j f_t on j
 *   with the lever a = r (paper) or r - delta/2 ("contact"); I = m r1^2 / 2.
 *
 * F (resistance) = sum over upper-wall contacts of the x-force on the particles; N = minus
 * the y-sum. The state of a replica is, per particle, (x, y, vx, vy, theta, omega), then
 * (X, int F dt, int N dt) since the window step; int F and int N are integrated with the
 * state, and the window resets them.
 *
 * Integrators:
 *   0 rk4:        classic RK4, contacts (delta > 0) re-evaluated at every stage; contact
 *                 flags synced after the step (xi = 0 where a contact began or ended).
 *   1 verlet:     velocity Verlet, forces at the new positions with the predicted velocity
 *                 v + dt a (theta with omega alike), xi by dt u_t, int F by the trapezoid rule;
 *                 flags synced after the step.
 *   2 rk4-event:  RK4 with the contact set frozen over a sub-step; when a delta changes
 *                 sign against its flag, the earliest crossing (linear estimate) is
 *                 bracketed and refined by the Illinois method on the RK4 map until
 *                 |delta| < tol; the state there is accepted, the flag flipped (xi = 0),
 *                 and the rest of the step follows (at most MAX_SUB sub-steps). The event
 *                 rule of ARCHITECTURE.md ("One time step").
 *
 * Contact identity: a wall contact is (particle, wall, semicircle index j mod 2L), a pair
 * contact (i, j); the history xi and the flags are kept per identity.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#define MAXN 16
#define MAX_SUB 32
#define MAXKEYS (MAXN * 2 * 2 * 16 + MAXN * (MAXN - 1) / 2)
#define STRIDE 6

typedef struct {
    int n, L2, rotation, tangential, contact_lever, clamp;
    double L, K, eta, Kt, etat, r1, r2, m, I, h, s, V, reach, tol;
} Model;

/* a replica's working set: state, its time derivative, the history xi and its rate */
typedef struct {
    double y[STRIDE * MAXN + 3];
    double xi[MAXKEYS];
} Vec;

static inline int dim(const Model *p) { return STRIDE * p->n + 3; }
static inline int wall_keys(const Model *p) { return p->n * 2 * p->L2; }
static inline int pair_key(const Model *p, int i, int j)
{
    return wall_keys(p) + i * p->n - i * (i + 1) / 2 + (j - i - 1);
}
static inline int nkeys(const Model *p) { return wall_keys(p) + (p->n > 1 ? p->n * (p->n - 1) / 2 : 1); }
static inline long fmod_floor(long a, long b) { long r = a % b; return r < 0 ? r + b : r; }

/* particle i in the frame of wall w: u = x - 1 - (s + X on the upper wall), and the
 * candidate semicircles j in [ceil(u - reach), floor(u + reach)] */
static inline void wall_frame(const Model *p, const double *y, int i, int w, double *u, long *first, int *count)
{
    double shift = w ? p->s + y[STRIDE * p->n] : 0.0;
    *u = y[STRIDE * i] - 1.0 - shift;
    *first = (long)ceil(*u - p->reach);
    *count = (int)((long)floor(*u + p->reach) - *first + 1);
}

static inline int wall_key(const Model *p, int i, int w, long j)
{
    return (i * 2 + w) * p->L2 + (int)fmod_floor(j, p->L2);
}

static inline double pair_dx(const Model *p, const double *y, int i, int j)
{
    double dx = y[STRIDE * i] - y[STRIDE * j];
    return dx - p->L * round(dx / p->L);
}

/* force of one contact on body i.  (sx, sy): x_i - x_j; (rvx, rvy): v_j - v_i.
 * Returns the force components, the slip rate u_t and f_t. */
static inline void contact(const Model *p, double sx, double sy, double dist, double overlap, double rvx, double rvy,
                           double ri, double wi, double rj, double wj, double xi, double *fx, double *fy,
                           double *ut, double *ft)
{
    double nx = sx / dist, ny = sy / dist;
    double fn = p->K * overlap + p->eta * (rvx * nx + rvy * ny);
    if (p->clamp && fn < 0.0) fn = 0.0;
    *fx = fn * nx;
    *fy = fn * ny;
    *ut = 0.0;
    *ft = 0.0;
    if (p->tangential) {
        double tx = ny, ty = -nx;
        *ut = rvx * tx + rvy * ty - ri * wi - rj * wj;
        *ft = p->Kt * xi + p->etat * *ut;
        *fx += *ft * tx;
        *fy += *ft * ty;
    }
}

static inline double lever(const Model *p, double r, double overlap)
{
    return p->contact_lever ? r - 0.5 * overlap : r;
}

/* right-hand side d/dt of (y, xi) at (y, xi).  flags == NULL: a contact acts when delta > 0,
 * else when its flag is set.  Returns F at this state. */
static double rhs(const Model *p, const Vec *s, const unsigned char *flags, Vec *d)
{
    const int n = p->n, D = dim(p), C = nkeys(p);
    const double *y = s->y;
    double F = 0.0, Nw = 0.0;
    for (int q = 0; q < D; ++q) d->y[q] = 0.0;
    for (int c = 0; c < C; ++c) d->xi[c] = 0.0;
    for (int i = 0; i < n; ++i) {
        const double *b = y + STRIDE * i;
        d->y[STRIDE * i] = b[2];
        d->y[STRIDE * i + 1] = b[3];
        if (p->rotation) d->y[STRIDE * i + 4] = b[5];
    }
    for (int i = 0; i < n; ++i) {
        const double *b = y + STRIDE * i;
        double wi = p->rotation ? b[5] : 0.0;
        double Fx = 0.0, Fy = 0.0, T = 0.0;
        for (int w = 0; w < 2; ++w) {
            double u;
            long first;
            int count;
            wall_frame(p, y, i, w, &u, &first, &count);
            double cy = w ? p->h : 0.0, wv = w ? p->V : 0.0;
            for (int q = 0; q < count; ++q) {
                long j = first + q;
                int key = wall_key(p, i, w, j);
                double sx = u - (double)j, sy = b[1] - cy;
                double dist = sqrt(sx * sx + sy * sy);
                double ov = p->r1 + p->r2 - dist;
                int touching = flags ? flags[key] != 0 : ov > 0.0;
                if (!touching) continue;
                double fx, fy, ut, ft;
                contact(p, sx, sy, dist, ov, wv - b[2], 0.0 - b[3], p->r1, wi, p->r2, 0.0, s->xi[key],
                        &fx, &fy, &ut, &ft);
                if (p->tangential) {
                    d->xi[key] = ut;
                    if (p->rotation) T += lever(p, p->r1, ov) * ft;
                }
                Fx += fx;
                Fy += fy;
                if (w) { F += fx; Nw -= fy; }
            }
        }
        d->y[STRIDE * i + 2] += Fx;
        d->y[STRIDE * i + 3] += Fy;
        d->y[STRIDE * i + 5] += T;
        for (int j = i + 1; j < n; ++j) {
            const double *c = y + STRIDE * j;
            int key = pair_key(p, i, j);
            double sx = pair_dx(p, y, i, j), sy = b[1] - c[1];
            double dist = sqrt(sx * sx + sy * sy);
            double ov = 2.0 * p->r1 - dist;
            int touching = flags ? flags[key] != 0 : ov > 0.0;
            if (!touching) continue;
            double wj = p->rotation ? c[5] : 0.0;
            double fx, fy, ut, ft;
            contact(p, sx, sy, dist, ov, c[2] - b[2], c[3] - b[3], p->r1, wi, p->r1, wj, s->xi[key],
                    &fx, &fy, &ut, &ft);
            if (p->tangential) {
                d->xi[key] = ut;
                if (p->rotation) {
                    d->y[STRIDE * i + 5] += lever(p, p->r1, ov) * ft;
                    d->y[STRIDE * j + 5] += lever(p, p->r1, ov) * ft;
                }
            }
            d->y[STRIDE * i + 2] += fx;
            d->y[STRIDE * i + 3] += fy;
            d->y[STRIDE * j + 2] -= fx;
            d->y[STRIDE * j + 3] -= fy;
        }
    }
    for (int i = 0; i < n; ++i) {
        d->y[STRIDE * i + 2] /= p->m;
        d->y[STRIDE * i + 3] /= p->m;
        d->y[STRIDE * i + 5] = p->rotation ? d->y[STRIDE * i + 5] / p->I : 0.0;
    }
    d->y[STRIDE * n] = p->V;
    d->y[STRIDE * n + 1] = F;
    d->y[STRIDE * n + 2] = Nw;
    return F;
}

/* dst = src (the used part only) */
static inline void copy_vec(const Model *p, Vec *dst, const Vec *src)
{
    memcpy(dst->y, src->y, sizeof(double) * dim(p));
    memcpy(dst->xi, src->xi, sizeof(double) * nkeys(p));
}

/* dst = a + c * k */
static inline void axpy(const Model *p, Vec *dst, const Vec *a, double c, const Vec *k)
{
    const int D = dim(p), C = nkeys(p);
    for (int q = 0; q < D; ++q) dst->y[q] = a->y[q] + c * k->y[q];
    if (p->tangential)
        for (int q = 0; q < C; ++q) dst->xi[q] = a->xi[q] + c * k->xi[q];
}

/* classic RK4 from s over h into out (flags frozen, or NULL) */
static void rk4(const Model *p, const Vec *s, const unsigned char *flags, double h, Vec *out, Vec *k)
{
    Vec tmp;
    const int D = dim(p), C = nkeys(p);
    rhs(p, s, flags, &k[0]);
    axpy(p, &tmp, s, 0.5 * h, &k[0]);
    rhs(p, &tmp, flags, &k[1]);
    axpy(p, &tmp, s, 0.5 * h, &k[1]);
    rhs(p, &tmp, flags, &k[2]);
    axpy(p, &tmp, s, h, &k[2]);
    rhs(p, &tmp, flags, &k[3]);
    double sixth = h / 6.0;
    for (int q = 0; q < D; ++q)
        out->y[q] = s->y[q] + sixth * (k[0].y[q] + 2.0 * k[1].y[q] + 2.0 * k[2].y[q] + k[3].y[q]);
    if (p->tangential)
        for (int q = 0; q < C; ++q)
            out->xi[q] = s->xi[q] + sixth * (k[0].xi[q] + 2.0 * k[1].xi[q] + 2.0 * k[2].xi[q] + k[3].xi[q]);
    else
        memcpy(out->xi, s->xi, sizeof(double) * C);
}

static inline double pair_overlap(const Model *p, const double *y, int i, int j)
{
    double sx = pair_dx(p, y, i, j), sy = y[STRIDE * i + 1] - y[STRIDE * j + 1];
    return 2.0 * p->r1 - sqrt(sx * sx + sy * sy);
}

/* delta of contact `key` at state y (-1 when that semicircle is not a candidate there) */
static double key_overlap(const Model *p, const double *y, int key)
{
    int wk = wall_keys(p);
    if (key >= wk) {
        int q = key - wk, i = 0;
        while (q >= p->n - 1 - i) { q -= p->n - 1 - i; ++i; }
        return pair_overlap(p, y, i, i + 1 + q);
    }
    int i = key / (2 * p->L2), w = (key / p->L2) % 2;
    double u;
    long first;
    int count;
    wall_frame(p, y, i, w, &u, &first, &count);
    double ov = -1.0;
    for (int q = 0; q < count; ++q) {
        long j = first + q;
        if (wall_key(p, i, w, j) == key) {
            double sx = u - (double)j, sy = y[STRIDE * i + 1] - (w ? p->h : 0.0);
            ov = p->r1 + p->r2 - sqrt(sx * sx + sy * sy);
        }
    }
    return ov;
}

/* flag = 1 if delta > band, 0 if delta < -band, else unchanged; xi = 0 where it changes */
static void sync_flags(const Model *p, Vec *s, unsigned char *flags, double band)
{
    for (int i = 0; i < p->n; ++i) {
        for (int w = 0; w < 2; ++w) {
            double u;
            long first;
            int count;
            wall_frame(p, s->y, i, w, &u, &first, &count);
            for (int q = 0; q < count; ++q) {
                long j = first + q;
                int key = wall_key(p, i, w, j);
                double sx = u - (double)j, sy = s->y[STRIDE * i + 1] - (w ? p->h : 0.0);
                double ov = p->r1 + p->r2 - sqrt(sx * sx + sy * sy);
                int now = ov > band ? 1 : (ov < -band ? 0 : flags[key]);
                if (now != flags[key]) { flags[key] = now; s->xi[key] = 0.0; }
            }
        }
        for (int j = i + 1; j < p->n; ++j) {
            int key = pair_key(p, i, j);
            double ov = pair_overlap(p, s->y, i, j);
            int now = ov > band ? 1 : (ov < -band ? 0 : flags[key]);
            if (now != flags[key]) { flags[key] = now; s->xi[key] = 0.0; }
        }
    }
}

/* the contact whose delta changed sign against its flag between a and b first (linear
 * estimate of the crossing); -1 if none.  g0, g1: its delta at a and at b. */
static int earliest_crossing(const Model *p, const Vec *a, const Vec *b, const unsigned char *flags,
                             double *g0, double *g1)
{
    int best = -1;
    double best_frac = 2.0;
    for (int i = 0; i < p->n; ++i) {
        for (int w = 0; w < 2; ++w) {
            double u;
            long first;
            int count;
            wall_frame(p, b->y, i, w, &u, &first, &count);
            for (int q = 0; q < count; ++q) {
                long j = first + q;
                int key = wall_key(p, i, w, j);
                double sx = u - (double)j, sy = b->y[STRIDE * i + 1] - (w ? p->h : 0.0);
                double end = p->r1 + p->r2 - sqrt(sx * sx + sy * sy);
                if ((end > 0.0) != (flags[key] != 0)) {
                    double start = key_overlap(p, a->y, key);
                    double frac = start != end ? start / (start - end) : 0.0;
                    if (frac < best_frac) { best_frac = frac; best = key; *g0 = start; *g1 = end; }
                }
            }
        }
        for (int j = i + 1; j < p->n; ++j) {
            int key = pair_key(p, i, j);
            double end = pair_overlap(p, b->y, i, j);
            if ((end > 0.0) != (flags[key] != 0)) {
                double start = pair_overlap(p, a->y, i, j);
                double frac = start != end ? start / (start - end) : 0.0;
                if (frac < best_frac) { best_frac = frac; best = key; *g0 = start; *g1 = end; }
            }
        }
    }
    return best;
}

/* one step of h with event location; returns whether the end state is clean (flags = delta > 0) */
static int rk4_event(const Model *p, Vec *s, unsigned char *flags, double h, int synced, long *substeps)
{
    Vec end, k[4];
    double remaining = h, trial = h, ta = 0.0, tb = 0.0, ga = 0.0, gb = 0.0;
    int sub = 0, need_sync = !synced, clean = 0, searching = 0, finalizing = 0;
    int key = -1, new_flag = 0, side = 0, iterations = 0;
    while (remaining > 0.0) {
        if (need_sync) { sync_flags(p, s, flags, p->tol); need_sync = 0; }
        rk4(p, s, flags, trial, &end, k);
        int accept = 0, toggle = 0;
        if (finalizing) {
            accept = toggle = 1;
        } else if (!searching) {
            key = earliest_crossing(p, s, &end, flags, &ga, &gb);
            if (key < 0 || sub >= MAX_SUB - 1) {
                accept = 1;
                clean = key < 0;
            } else if ((ga > 0.0) != (flags[key] != 0)) {
                /* delta already across 0 (inside the band) at the sub-step start: flip there, redo */
                flags[key] = !flags[key];
                s->xi[key] = 0.0;
                ++sub;
            } else {
                searching = 1;
                new_flag = !flags[key];
                ta = 0.0;
                tb = trial;
                side = 0;
                iterations = 0;
                if (fabs(gb) < p->tol) accept = toggle = 1;
            }
        } else {
            ++iterations;
            double gm = key_overlap(p, end.y, key);
            int at_tb = (gm > 0.0) == new_flag;
            if (at_tb) {   /* Illinois: halve the stale end's value when the same side repeats */
                tb = trial; gb = gm;
                if (side == -1) ga *= 0.5;
                side = -1;
            } else {
                ta = trial; ga = gm;
                if (side == 1) gb *= 0.5;
                side = 1;
            }
            if (fabs(gm) < p->tol) {
                accept = toggle = 1;
            } else if (tb - ta <= 1e-13 * h || iterations >= 40) {
                if (at_tb) accept = toggle = 1;
                else { finalizing = 1; trial = tb; }
            }
        }
        if (accept) {
            copy_vec(p, s, &end);
            if (toggle) {
                flags[key] = new_flag;
                s->xi[key] = 0.0;
                remaining -= trial;
            } else {
                remaining = 0.0;
            }
            ++sub;
            searching = finalizing = 0;
            need_sync = 1;
            trial = remaining;
        } else if (searching && !finalizing) {
            double tm = (ta * gb - tb * ga) / (gb - ga);
            if (!(tm > ta && tm < tb)) tm = 0.5 * (ta + tb);
            trial = tm;
        }
    }
    *substeps += sub;
    return clean;
}

/* velocity Verlet over h; ds holds d/dt of s on entry and is updated (contacts: delta > 0).
 * Positions (x, y, theta, X) advance with the half-step velocities, the forces are taken at
 * the new positions with the predicted velocity v + h a, xi advances by h u_t, and int F dt,
 * int N dt by the trapezoid rule. */
static void verlet(const Model *p, Vec *s, Vec *ds, double h)
{
    Vec tmp, half, d2;
    const int n = p->n, C = nkeys(p);
    copy_vec(p, &tmp, s);
    for (int i = 0; i < n; ++i) {
        static const int pos[3] = {0, 1, 4}, vel[3] = {2, 3, 5};
        for (int c = 0; c < 3; ++c) {
            int q = STRIDE * i;
            double hv = s->y[q + vel[c]] + 0.5 * h * ds->y[q + vel[c]];
            tmp.y[q + pos[c]] = s->y[q + pos[c]] + h * hv;
            tmp.y[q + vel[c]] = hv + 0.5 * h * ds->y[q + vel[c]];
            half.y[q + vel[c]] = hv;
        }
    }
    tmp.y[STRIDE * n] = s->y[STRIDE * n] + h * p->V;
    if (p->tangential)
        for (int c = 0; c < C; ++c) tmp.xi[c] = s->xi[c] + h * ds->xi[c];
    rhs(p, &tmp, NULL, &d2);
    for (int i = 0; i < n; ++i) {
        static const int vel[3] = {2, 3, 5};
        for (int c = 0; c < 3; ++c) {
            int q = STRIDE * i + vel[c];
            tmp.y[q] = half.y[q] + 0.5 * h * d2.y[q];
        }
    }
    for (int c = 1; c < 3; ++c)
        tmp.y[STRIDE * n + c] = s->y[STRIDE * n + c] + 0.5 * h * (ds->y[STRIDE * n + c] + d2.y[STRIDE * n + c]);
    copy_vec(p, s, &tmp);
    copy_vec(p, ds, &d2);
}

static void run_one(const Model *p, int integrator, double *st, double dt, long n_steps, long n_window,
                    long *substeps)
{
    Vec s, end, k[4];
    unsigned char flags[MAXKEYS];
    const int D = dim(p), n = p->n;
    memset(&s, 0, sizeof s);
    memset(flags, 0, sizeof flags);
    for (int q = 0; q < D; ++q) s.y[q] = st[q];
    /* contact flags of the start: delta > 0 */
    sync_flags(p, &s, flags, 0.0);
    int synced = 1;
    if (integrator == 1) rhs(p, &s, NULL, &k[0]);   /* Verlet: d/dt of the start */
    for (long step = 0; step < n_steps; ++step) {
        if (step == n_window) { s.y[STRIDE * n + 1] = 0.0; s.y[STRIDE * n + 2] = 0.0; }
        if (integrator == 2) {
            synced = rk4_event(p, &s, flags, dt, synced, substeps);
        } else if (integrator == 1) {
            verlet(p, &s, &k[0], dt);
            if (p->tangential) sync_flags(p, &s, flags, 0.0);
        } else {
            rk4(p, &s, NULL, dt, &end, k);
            copy_vec(p, &s, &end);
            if (p->tangential) sync_flags(p, &s, flags, 0.0);
        }
    }
    for (int q = 0; q < D; ++q) st[q] = s.y[q];
}

/* par: n, L, K, eta, Kt, eta_t, r1, r2, m, I, h, s, V, rotation, tangential, lever (1: contact),
 * clamp, reach, tol.  st: R states of 6 n + 3 doubles, advanced in place.  Returns the
 * number of rk4-event sub-steps taken (all replicas), or -1 for a model it cannot hold. */
long run_model(int integrator, int R, double *st, const double *par, double dt, long n_steps, long n_window,
               int threads)
{
    Model p;
    p.n = (int)par[0]; p.L = par[1]; p.K = par[2]; p.eta = par[3]; p.Kt = par[4]; p.etat = par[5];
    p.r1 = par[6]; p.r2 = par[7]; p.m = par[8]; p.I = par[9]; p.h = par[10]; p.s = par[11]; p.V = par[12];
    p.rotation = par[13] != 0.0; p.tangential = par[14] != 0.0; p.contact_lever = par[15] != 0.0;
    p.clamp = par[16] != 0.0; p.reach = par[17]; p.tol = par[18];
    p.L2 = (int)(2.0 * p.L + 0.5);
    if (p.n < 1 || p.n > MAXN || p.L2 < 2 || p.L2 > 32 || fabs(p.L2 - 2.0 * p.L) > 1e-9) return -1;
    long total = 0;
#ifdef _OPENMP
    if (threads > 0) omp_set_num_threads(threads);
#endif
#pragma omp parallel for schedule(static, 1) reduction(+ : total)
    for (int r = 0; r < R; ++r) {
        long sub = 0;
        run_one(&p, integrator, st + (long)r * dim(&p), dt, n_steps, n_window, &sub);
        total += sub;
    }
    return total;
}
