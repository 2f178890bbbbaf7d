/* C reference ("native floor") for the one-particle scene of taifric (docs/MODEL.md).
 *
 * Same scene, integrator and dt as taifric's "rk4" (contacts re-evaluated at every
 * stage) and "verlet" (forces at the new positions with the predicted velocity
 * v + dt a; integral of F by the trapezoid rule).  One particle, L = 1, lower wall
 * semicircles at (j, 0), upper at (j + s + X, h), X' = V.  The state of a replica
 * is st[r*6 + (x, y, vx, vy, X, IF)]; IF = integral of F since the window step.
 *
 * run_scalar: one replica at a time (the loop every peer uses), OpenMP over replicas.
 * run_simd:   replicas in lane groups of SIMD_W (structure of arrays, branch-free
 *             contacts), the "beyond the peers" experiment.
 */
#include <math.h>
#ifdef _OPENMP
#include <omp.h>
#endif

typedef struct { double K, eta, r1, r2, m, h, s, V; } Par;

/* right-hand side: accelerations and the resistance force F on the upper wall */
static inline void rhs(double x, double y, double vx, double vy, double X, const Par *p,
                       double *ax, double *ay, double *res)
{
    double Fx = 0.0, Fy = 0.0, R = 0.0;
    for (int w = 0; w < 2; ++w) {
        double u = x - 1.0 - (w ? p->s + X : 0.0);
        double cy = w ? p->h : 0.0;
        double j0 = floor(u);
        double wv = w ? p->V : 0.0;
        for (int q = 0; q < 2; ++q) {
            double sx = u - (j0 + q), sy = y - cy;
            double d = sqrt(sx * sx + sy * sy);
            double ov = p->r1 + p->r2 - d;
            if (ov > 0.0) {
                double nx = sx / d, ny = sy / d;
                double f = p->K * ov + p->eta * ((wv - vx) * nx + (0.0 - vy) * ny);
                Fx += f * nx;
                Fy += f * ny;
                if (w) R += f * nx;
            }
        }
    }
    *ax = Fx / p->m;
    *ay = Fy / p->m;
    *res = R;
}

static void rk4_one(double *st, const Par *p, double dt, long n_steps, long n_window)
{
    double x = st[0], y = st[1], vx = st[2], vy = st[3], X = st[4], IF = st[5];
    const double V = p->V, hh = 0.5 * dt, sixth = dt / 6.0;
    for (long s = 0; s < n_steps; ++s) {
        if (s == n_window) IF = 0.0;
        double a1x, a1y, f1, a2x, a2y, f2, a3x, a3y, f3, a4x, a4y, f4;
        rhs(x, y, vx, vy, X, p, &a1x, &a1y, &f1);
        rhs(x + hh * vx, y + hh * vy, vx + hh * a1x, vy + hh * a1y, X + hh * V, p, &a2x, &a2y, &f2);
        double v2x = vx + hh * a1x, v2y = vy + hh * a1y;
        rhs(x + hh * v2x, y + hh * v2y, vx + hh * a2x, vy + hh * a2y, X + hh * V, p, &a3x, &a3y, &f3);
        double v3x = vx + hh * a2x, v3y = vy + hh * a2y;
        rhs(x + dt * v3x, y + dt * v3y, vx + dt * a3x, vy + dt * a3y, X + dt * V, p, &a4x, &a4y, &f4);
        double v4x = vx + dt * a3x, v4y = vy + dt * a3y;
        x += sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x);
        y += sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y);
        vx += sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x);
        vy += sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y);
        X += sixth * (V + 2.0 * V + 2.0 * V + V);
        IF += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4);
    }
    st[0] = x; st[1] = y; st[2] = vx; st[3] = vy; st[4] = X; st[5] = IF;
}

static void verlet_one(double *st, const Par *p, double dt, long n_steps, long n_window)
{
    double x = st[0], y = st[1], vx = st[2], vy = st[3], X = st[4], IF = st[5];
    const double V = p->V, hh = 0.5 * dt;
    double ax, ay, f;
    rhs(x, y, vx, vy, X, p, &ax, &ay, &f);
    for (long s = 0; s < n_steps; ++s) {
        if (s == n_window) IF = 0.0;
        double hx = vx + hh * ax, hy = vy + hh * ay;
        x = x + dt * hx;
        y = y + dt * hy;
        X = X + dt * V;
        double bx, by, g;
        rhs(x, y, hx + hh * ax, hy + hh * ay, X, p, &bx, &by, &g);
        vx = hx + hh * bx;
        vy = hy + hh * by;
        IF = IF + hh * (f + g);
        ax = bx; ay = by; f = g;
    }
    st[0] = x; st[1] = y; st[2] = vx; st[3] = vy; st[4] = X; st[5] = IF;
}

/* integrator: 0 rk4, 1 verlet.  par: K, eta, r1, r2, m, h, s, V (shared by all replicas). */
void run_scalar(int integrator, int R, double *st, const double *par, double dt,
                long n_steps, long n_window, int threads)
{
    Par p = {par[0], par[1], par[2], par[3], par[4], par[5], par[6], par[7]};
#ifdef _OPENMP
    if (threads > 0) omp_set_num_threads(threads);
#endif
#pragma omp parallel for schedule(static, 1)
    for (int r = 0; r < R; ++r) {
        if (integrator == 0) rk4_one(st + 6 * r, &p, dt, n_steps, n_window);
        else verlet_one(st + 6 * r, &p, dt, n_steps, n_window);
    }
}

/* ---------------------------------------------------------------- SIMD over replicas */
#ifndef SIMD_W
#define SIMD_W 8
#endif

/* one wall semicircle centred at (cx, cy) moving at (wv, 0): adds the force on the particle */
static inline void contact_v(double sx, double sy, double wv, double vx, double vy, const Par *p,
                             double *Fx, double *Fy, double *fx_out)
{
    double d = sqrt(sx * sx + sy * sy);
    double ov = p->r1 + p->r2 - d;
    double nx = sx / d, ny = sy / d;
    double f = p->K * ov + p->eta * ((wv - vx) * nx + (0.0 - vy) * ny);
    f = ov > 0.0 ? f : 0.0;           /* branch-free: every lane computes every candidate */
    *Fx += f * nx;
    *Fy += f * ny;
    *fx_out = f * nx;
}

static inline void rhs_v(const double *x, const double *y, const double *vx, const double *vy,
                         const double *X, const Par *pp, double *ax, double *ay, double *res)
{
    const Par par = *pp;   /* local copy: no aliasing with the outputs, so the lane loop vectorises */
    const Par *p = &par;
#pragma omp simd
    for (int l = 0; l < SIMD_W; ++l) {
        double Fx = 0.0, Fy = 0.0, g0, g1;
        double u = x[l] - 1.0;
        double j0 = floor(u);
        contact_v(u - j0, y[l], 0.0, vx[l], vy[l], p, &Fx, &Fy, &g0);
        contact_v(u - (j0 + 1.0), y[l], 0.0, vx[l], vy[l], p, &Fx, &Fy, &g1);
        double uu = x[l] - 1.0 - (p->s + X[l]);
        double k0 = floor(uu);
        contact_v(uu - k0, y[l] - p->h, p->V, vx[l], vy[l], p, &Fx, &Fy, &g0);
        double R = 0.0 + g0;
        contact_v(uu - (k0 + 1.0), y[l] - p->h, p->V, vx[l], vy[l], p, &Fx, &Fy, &g1);
        R += g1;
        ax[l] = Fx / p->m;
        ay[l] = Fy / p->m;
        res[l] = R;
    }
}

static void rk4_block(double *st, int lanes, const Par *p, double dt, long n_steps, long n_window)
{
    double x[SIMD_W], y[SIMD_W], vx[SIMD_W], vy[SIMD_W], X[SIMD_W], IF[SIMD_W];
    double tx[SIMD_W], ty[SIMD_W], tvx[SIMD_W], tvy[SIMD_W], tX[SIMD_W];
    double ax[4][SIMD_W], ay[4][SIMD_W], fr[4][SIMD_W], kx[4][SIMD_W], ky[4][SIMD_W];
    for (int l = 0; l < SIMD_W; ++l) {
        int q = l < lanes ? l : lanes - 1;  /* pad with copies of the last replica */
        x[l] = st[6 * q]; y[l] = st[6 * q + 1]; vx[l] = st[6 * q + 2]; vy[l] = st[6 * q + 3];
        X[l] = st[6 * q + 4]; IF[l] = st[6 * q + 5];
    }
    const double V = p->V, hh = 0.5 * dt, sixth = dt / 6.0;
    const double c[3] = {hh, hh, dt};
    for (long s = 0; s < n_steps; ++s) {
        if (s == n_window)
            for (int l = 0; l < SIMD_W; ++l) IF[l] = 0.0;
        rhs_v(x, y, vx, vy, X, p, ax[0], ay[0], fr[0]);
        for (int l = 0; l < SIMD_W; ++l) { kx[0][l] = vx[l]; ky[0][l] = vy[l]; }
        for (int k = 0; k < 3; ++k) {
#pragma omp simd
            for (int l = 0; l < SIMD_W; ++l) {
                tx[l] = x[l] + c[k] * kx[k][l];
                ty[l] = y[l] + c[k] * ky[k][l];
                tvx[l] = vx[l] + c[k] * ax[k][l];
                tvy[l] = vy[l] + c[k] * ay[k][l];
                tX[l] = X[l] + c[k] * V;
                kx[k + 1][l] = tvx[l];
                ky[k + 1][l] = tvy[l];
            }
            rhs_v(tx, ty, tvx, tvy, tX, p, ax[k + 1], ay[k + 1], fr[k + 1]);
        }
#pragma omp simd
        for (int l = 0; l < SIMD_W; ++l) {
            x[l] += sixth * (kx[0][l] + 2.0 * kx[1][l] + 2.0 * kx[2][l] + kx[3][l]);
            y[l] += sixth * (ky[0][l] + 2.0 * ky[1][l] + 2.0 * ky[2][l] + ky[3][l]);
            vx[l] += sixth * (ax[0][l] + 2.0 * ax[1][l] + 2.0 * ax[2][l] + ax[3][l]);
            vy[l] += sixth * (ay[0][l] + 2.0 * ay[1][l] + 2.0 * ay[2][l] + ay[3][l]);
            X[l] += sixth * (V + 2.0 * V + 2.0 * V + V);
            IF[l] += sixth * (fr[0][l] + 2.0 * fr[1][l] + 2.0 * fr[2][l] + fr[3][l]);
        }
    }
    for (int l = 0; l < lanes; ++l) {
        st[6 * l] = x[l]; st[6 * l + 1] = y[l]; st[6 * l + 2] = vx[l]; st[6 * l + 3] = vy[l];
        st[6 * l + 4] = X[l]; st[6 * l + 5] = IF[l];
    }
}

static void verlet_block(double *st, int lanes, const Par *p, double dt, long n_steps, long n_window)
{
    double x[SIMD_W], y[SIMD_W], vx[SIMD_W], vy[SIMD_W], X[SIMD_W], IF[SIMD_W];
    double ax[SIMD_W], ay[SIMD_W], f[SIMD_W], bx[SIMD_W], by[SIMD_W], g[SIMD_W];
    double hx[SIMD_W], hy[SIMD_W], px[SIMD_W], py[SIMD_W];
    for (int l = 0; l < SIMD_W; ++l) {
        int q = l < lanes ? l : lanes - 1;
        x[l] = st[6 * q]; y[l] = st[6 * q + 1]; vx[l] = st[6 * q + 2]; vy[l] = st[6 * q + 3];
        X[l] = st[6 * q + 4]; IF[l] = st[6 * q + 5];
    }
    const double V = p->V, hh = 0.5 * dt;
    rhs_v(x, y, vx, vy, X, p, ax, ay, f);
    for (long s = 0; s < n_steps; ++s) {
        if (s == n_window)
            for (int l = 0; l < SIMD_W; ++l) IF[l] = 0.0;
#pragma omp simd
        for (int l = 0; l < SIMD_W; ++l) {
            hx[l] = vx[l] + hh * ax[l]; hy[l] = vy[l] + hh * ay[l];
            x[l] = x[l] + dt * hx[l]; y[l] = y[l] + dt * hy[l]; X[l] = X[l] + dt * V;
            px[l] = hx[l] + hh * ax[l]; py[l] = hy[l] + hh * ay[l];
        }
        rhs_v(x, y, px, py, X, p, bx, by, g);
#pragma omp simd
        for (int l = 0; l < SIMD_W; ++l) {
            vx[l] = hx[l] + hh * bx[l]; vy[l] = hy[l] + hh * by[l];
            IF[l] = IF[l] + hh * (f[l] + g[l]);
            ax[l] = bx[l]; ay[l] = by[l]; f[l] = g[l];
        }
    }
    for (int l = 0; l < lanes; ++l) {
        st[6 * l] = x[l]; st[6 * l + 1] = y[l]; st[6 * l + 2] = vx[l]; st[6 * l + 3] = vy[l];
        st[6 * l + 4] = X[l]; st[6 * l + 5] = IF[l];
    }
}

int simd_width(void) { return SIMD_W; }

void run_simd(int integrator, int R, double *st, const double *par, double dt,
              long n_steps, long n_window, int threads)
{
    Par p = {par[0], par[1], par[2], par[3], par[4], par[5], par[6], par[7]};
    int nb = (R + SIMD_W - 1) / SIMD_W;
#ifdef _OPENMP
    if (threads > 0) omp_set_num_threads(threads);
#endif
#pragma omp parallel for schedule(static, 1)
    for (int b = 0; b < nb; ++b) {
        int lanes = R - b * SIMD_W < SIMD_W ? R - b * SIMD_W : SIMD_W;
        if (integrator == 0) rk4_block(st + 6 * b * SIMD_W, lanes, &p, dt, n_steps, n_window);
        else verlet_block(st + 6 * b * SIMD_W, lanes, &p, dt, n_steps, n_window);
    }
}
