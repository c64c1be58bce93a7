/* hysteresis.c - ARCHITECTURE.md step 4: the virtual sensor of joint torsion, eqs. (13)-(16).
 *
 *   alpha(D) = k1 D + k3 D^3 (14),  beta(x) = k1 x + k3 x^3 (15),
 *   dx = dD (1 - (psi sgn(dD x) + xi)|x|^eta)  (16, in the torsion domain: rate-independent),
 *   D~_k = root of F(D) = w alpha(D) + (1-w) beta(x + g (D - D~_{k-1})) - r_k     (13, implicit)
 * with g the factor of (16) on the old x. Eq. (13) is solved implicitly because the explicit
 * form (beta on the old x) is unstable for w < 0.5 (ARCHITECTURE.md step 4). F is strictly
 * increasing and the root is bracketed, so a bracketed Newton iteration converges; within a
 * control period the torque changes little and it stops after 2-3 iterations, at one LSB of the
 * Q16 torque (at most 3 on Fig. 6, 4 on the random parameter sets: tests/test_pil.py). Issue 12
 * item 4 made it cheaper: no second evaluation at D~_{k-1}, Chebyshev's third-order step, k3 D^2
 * shared by F, F' and F'', one rounding per torque; its second round: no torque evaluation for the
 * entry check (the step keeps it), the bracket from a reciprocal of k1 w (FIXED_POINT.md
 * "Nonlinear functions", "Divisions"). Issue 25: the root is first sought on F's own cubic
 * polynomial in the step, with one evaluation of F at its end; the bracketed solve decides only
 * where that point misses the stop (2 of 90,018 joint steps on Fig. 6) or the polynomial's domain.
 *
 * Torsion and x are deg Q28 with |D| <= 2 deg: then with k3 <= 131071 Nm/deg^3 (checked at load)
 * every product below stays under 2^63 (bounds at each line). The cubic is evaluated as
 * (k3 D^2) D, not k3 (D^3): D^3 in Q28 would lose all bits for D < 1e-3 deg.
 */
#include "blocks.h"
#include "q.h"
#include "qmath.h"

#define D_LIM_Q28 ((int64_t)1 << 29)       /* +-2 deg */
#define ONE_Q30 ((int64_t)1 << 30)
#define CHEB_N_MAX_Q28 ((int64_t)1 << 24)   /* 0.06 deg: above it, plain Newton (and no overflow) */
#define VS_F_TOL_Q16 1                     /* stop at |F| <= 1 LSB of the Q16 torque */
/* the polynomial's domain (issue 25), each bound keeping its products below 2^63: A1 in [1, 2^15)
 * Nm/deg (a normalised 32-bit reciprocal), |dtau| < 2^31 LSB (int32), |h| < 2^24 LSB (0.06 deg),
 * |c2|, c3 <= 1024 /deg, /deg^2 (Table II: <= 22 and <= 667, FIXED_POINT.md); outside it, or after
 * VS_POLY_MAX_ITER iterations, the bracketed solve */
#define VS_POLY_A1_MIN_Q16 ((int64_t)1 << 16)
#define VS_POLY_A1_MAX_Q16 ((int64_t)1 << 31)
#define VS_POLY_DTAU_MAX_Q16 ((int64_t)1 << 31)
#define VS_POLY_H_MAX_Q28 ((int64_t)1 << 24)
#define VS_POLY_C_MAX_Q28 ((int64_t)1 << 38)
#define VS_POLY_MAX_ITER 6

/* D clamped to +-2 deg, where every bound below holds; int32 so that the products with it are
 * 32x32->64 (one SMULL on Cortex-M4 instead of a 64x64 sequence) */
static int32_t d_lim(int64_t d_q28)
{
    return (int32_t)q_clamp64(d_q28, -D_LIM_Q28, D_LIM_Q28);
}

static int64_t k3d2_q14(const jfw_config_t *cfg, int32_t d_q28)
{
    int64_t d2 = q_rshr64((int64_t)d_q28 * d_q28, 26);   /* Q30, <= 2^32 (4 deg^2)        */
    return q_rshr64((int64_t)cfg->k3_q12 * d2, 28);       /* k3 d^2, Nm/deg Q14: 2^29 2^32 */
}

/* eq. (14) at a clamped D whose k3 D^2 is known; k1 D (Q44 < 2^60, to Q42) and k3 D^2 D (Q42
 * < 2^62) are summed before the one rounding to Q16 (issue 12 item 4: two roundings were up to
 * one LSB, and the solver's |F| <= 1 LSB stop saw it) */
static int64_t alpha_k_q16(const jfw_config_t *cfg, int32_t d_q28, int64_t k3d2)
{
    return q_rshr64(q_rshr64((int64_t)cfg->k1_q16 * d_q28, 2) + k3d2 * d_q28, 26);
}

int64_t jfw_alpha_q16(const jfw_config_t *cfg, int64_t d_q28)
{
    int32_t d = d_lim(d_q28);
    return alpha_k_q16(cfg, d, k3d2_q14(cfg, d));
}

/* a point (D, X) of the solve, clamped, with k3 D^2 and k3 X^2: F, F' and F'' there share them */
typedef struct {
    int32_t d, x;
    int64_t k3d2, k3x2;
} vs_point_t;

static vs_point_t vs_point(const jfw_config_t *cfg, int32_t d_q28, int64_t x_q28)
{
    vs_point_t pt;
    pt.d = d_q28 < -(int32_t)D_LIM_Q28 ? -(int32_t)D_LIM_Q28 : (d_q28 > (int32_t)D_LIM_Q28 ? (int32_t)D_LIM_Q28 : d_q28);
    pt.x = d_lim(x_q28);
    pt.k3d2 = k3d2_q14(cfg, pt.d);
    pt.k3x2 = k3d2_q14(cfg, pt.x);
    return pt;
}

/* the same for D and X known within +-2 deg: no clamps (issue 25: the polynomial's point, |D -
 * D~_{k-1}| < 2^24 LSB, ~20 Cortex-M4 instructions of 64-bit compares per step) */
static vs_point_t vs_point_in(const jfw_config_t *cfg, int32_t d_q28, int32_t x_q28)
{
    vs_point_t pt;
    pt.d = d_q28;
    pt.x = x_q28;
    pt.k3d2 = k3d2_q14(cfg, d_q28);
    pt.k3x2 = k3d2_q14(cfg, x_q28);
    return pt;
}

/* w alpha(D) + (1-w) beta(X), Nm Q16; each term < 2^37 Q16, times its Q24 weight < 2^61, the
 * two (weights summing to 1) < 2^61 too: one rounding of the sum instead of one per term */
static int64_t torque_q16(const jfw_config_t *cfg, const vs_point_t *pt)
{
    return q_rshr64((int64_t)cfg->w_q24 * alpha_k_q16(cfg, pt->d, pt->k3d2)
                    + (int64_t)cfg->one_minus_w_q24 * alpha_k_q16(cfg, pt->x, pt->k3x2), 24);
}

/* F' = w alpha'(D) + (1-w) alpha'(X) g, alpha' = k1 + 3 k3 D^2 (Q14 -> Q16: 3 * 4), Nm/deg Q16 */
static int64_t slope_q16(const jfw_config_t *cfg, const vs_point_t *pt, int64_t g_q24)
{
    int64_t da = (int64_t)cfg->k1_q16 + 12 * pt->k3d2, dx = (int64_t)cfg->k1_q16 + 12 * pt->k3x2;
    return q_rshr64((int64_t)cfg->w_q24 * da, 24)
         + q_rshr64(q_rshr64((int64_t)cfg->one_minus_w_q24 * dx, 24) * g_q24, 24);
}

/* F'' = w 6 k3 D + (1-w) g^2 6 k3 X, Nm/deg^2 Q16: 6 k3 < 2^32 (Q12), |D| <= 2^29, so 6 k3 D
 * < 2^61.6 (Q40) and < 2^37.6 in Q16; g^2 applied as two Q24 factors < 2^25, each product < 2^63 */
static int64_t curvature_q16(const jfw_config_t *cfg, const vs_point_t *pt, int64_t g_q24)
{
    int64_t k6 = 6 * (int64_t)cfg->k3_q12;
    int64_t ad = q_rshr64(k6 * pt->d, 24), ax = q_rshr64(k6 * pt->x, 24);
    return q_rshr64((int64_t)cfg->w_q24 * ad, 24)
         + q_rshr64(q_rshr64(q_rshr64((int64_t)cfg->one_minus_w_q24 * ax, 24) * g_q24, 24) * g_q24, 24);
}

int32_t jfw_vs_update(const jfw_config_t *cfg, int32_t *x_q28, int32_t *delta_q28, int32_t r_q16)
{
    return jfw_vs_update_iter(cfg, x_q28, delta_q28, r_q16, NULL, NULL);
}

int32_t jfw_vs_update_iter(const jfw_config_t *cfg, int32_t *x_q28, int32_t *delta_q28, int32_t r_q16,
                           uint8_t *iterations, jfw_vs_kept_t *kept)
{
    /* the step's entry check first, before anything the solve needs: the compiler can return from
     * it without the solve's frame (issue 12 item 4, fourth round: half of Fig. 6's steps, the
     * joint at rest, end here) */
    if (kept && q_abs64((int64_t)r_q16 - kept->tau_q16) <= VS_F_TOL_Q16) {
        if (iterations) {
            *iterations = 0;
        }
        return *delta_q28;
    }
    /* D, the bracket and its far end are int32 (within +-2 deg, or D~_{k-1} itself): their
     * compares and the products with them are 32-bit on Cortex-M4 */
    const int32_t d0 = *delta_q28, x0 = *x_q28;
    vs_point_t pt;
    /* the torque at the state: the step keeps it from the last solve's last evaluation (issue 12
     * item 4: the entry check of every step was a torque evaluation, ~80 Cortex-M4 instructions) */
    int64_t tau;
    if (kept) {
        tau = kept->tau_q16;
    } else {
        pt = vs_point(cfg, d0, x0);
        tau = torque_q16(cfg, &pt);
    }
    const int64_t dtau0 = (int64_t)r_q16 - tau;
    int64_t dtau = dtau0;
    if (q_abs64(dtau) <= VS_F_TOL_Q16) {
        if (iterations) {
            *iterations = 0;
        }
        return *delta_q28;                 /* D~_{k-1} is the root to the solve's tolerance */
    }
    const int dir = dtau > 0 ? 1 : -1;
    if (kept) {
        /* F' and F'' of the first iteration at the state, whose k3 D^2 and k3 x^2 the last solve
         * evaluated (issue 12 item 4, fourth round: ~50 Cortex-M4 instructions per solve); D~_{k-1}
         * and x are within +-2 deg, so the point is them unclamped */
        pt.d = d0;
        pt.x = x0;
        pt.k3d2 = kept->k3d2_q14;
        pt.k3x2 = kept->k3x2_q14;
    }
    /* g = 1 - (psi sgn(dD x) + xi)|x|^eta, eq. (16); >= 0 inside +-x_sat, < 2 as psi, xi >= 0 */
    int64_t sgn = (x0 == 0) ? 0 : ((x0 > 0) == (dir > 0) ? 1 : -1);
    int64_t coef_q16 = sgn * cfg->psi_q16 + cfg->xi_q16;                  /* |.| < 2^32 */
    /* <= 1/(psi+xi); Table II's eta = 1.5 as |x| sqrt|x| (issue 12 item 4, third round) */
    int64_t p_q30 = cfg->eta_is_1p5 ? q_pow15_abs_q30(x0) : q_pow_abs_q30(x0, cfg->eta_q24);
    int64_t g_q30 = q_clamp64(ONE_Q30 - q_rshr64(coef_q16 * p_q30, 16), 0, 2 * ONE_Q30);
    const int64_t g_q24 = g_q30 >> 6;
    int it = 0;                            /* iterations begun: the count the caller is told */
    int32_t d = d0;
    int32_t d_tau = d0;                    /* the D that tau was evaluated at */
    int64_t x_tau = x0;                    /* and its x of eq. (16), before the clamp to x_sat */
    bool solved = false, evaluated = false;
    /* issue 25: eq. (13) on its own Taylor polynomial. With g fixed within the step F is a cubic
     * in h = D - D~_{k-1}, so F(D~_{k-1} + h) = F0 + A1 h + A2 h^2 + A3 h^3 exactly, and divided by
     * A1 = F'(D~_{k-1}): q(h) = n0 + h + c2 h^2 + c3 h^3. Newton runs on q in Q28 with 32x32 and
     * 64x32 products and one 32-bit division per iteration; only the end point is evaluated with
     * eq. (13)'s own torque, and it is taken only if |F| <= 1 LSB there, the stop of the bracketed
     * solve below, which runs from the start otherwise (FIXED_POINT.md "The solve on its
     * polynomial"). The polynomial proposes, the exact F decides: the error budget stays the
     * bracketed solve's */
    const vs_point_t pt0 = pt;
    const int64_t fp0 = slope_q16(cfg, &pt0, g_q24);                   /* A1, Nm/deg Q16 */
    if (fp0 >= VS_POLY_A1_MIN_Q16 && fp0 < VS_POLY_A1_MAX_Q16 && q_abs64(dtau0) < VS_POLY_DTAU_MAX_Q16) {
        /* 1/A1 = R 2^(s - 63) 2^16 for A1 = m 2^-s in Q16 units, m in [2^31, 2^32) */
        const unsigned s = q_clz32((uint32_t)fp0);
        const uint32_t rcp = q_recip_u32((uint32_t)fp0 << s);
        /* n0 = F0 / A1 (Q28 deg): F0 R 2^(s - 35), F0 = -dtau < 2^31, R < 2^32 */
        const int64_t n0 = -q_rshr64((int64_t)dtau0 * rcp, 35u - s);
        /* c2 = F'' / (2 A1) = A2 / A1, A2 = 3 k3 (w D~ + (1-w) g^2 x): the weighted point in Q28
         * (|w D~| <= 2^29, (1-w) g^2 < 2^26 in Q24, times |x| <= 2^28), 3 k3 < 2^30.6 in Q12, A2 in
         * Q11 (< 2^31 checked) times R 2^(s - 32) */
        const uint64_t g2 = ((uint64_t)g_q30 * (uint64_t)g_q30) >> 30;          /* < 2^32 */
        const int64_t vg2_q24 = (int64_t)(((uint64_t)(uint32_t)cfg->one_minus_w_q24 * g2) >> 30);
        const int64_t s2_q28 = q_rshr64((int64_t)cfg->w_q24 * d0 + vg2_q24 * x0, 24);   /* < 2^30 */
        const int64_t fpp_q12 = q_rshr64(3 * (int64_t)cfg->k3_q12 * s2_q28, 27);        /* 2 A2 */
        /* c3 = A3 / A1, A3 = k3 (w + (1-w) g^3): g^3 < 8 (Q30 < 2^33), w + (1-w) g^3 < 2^27 in
         * Q24, A3 < 2^20 Nm/deg^3 = 2^30 in Q10, times R 2^(s - 29) */
        const uint64_t g3 = (g2 * (uint64_t)g_q30) >> 30;                        /* < 2^33 */
        const int64_t wg3_q24 = cfg->w_q24 + (int64_t)(((uint64_t)(uint32_t)cfg->one_minus_w_q24 * g3) >> 30);
        const int64_t a3_q10 = q_rshr64(cfg->k3_q12 * wg3_q24, 26);
        if (q_abs64(fpp_q12) <= Q_INT32_MAX && q_abs64(n0) < VS_POLY_H_MAX_Q28) {
            const int64_t c2 = q_rshr64(fpp_q12 * rcp, 32u - s);                 /* Q28 1/deg */
            const int64_t c3 = q_rshr64(a3_q10 * rcp, 29u - s);                  /* Q28 1/deg^2 */
            if (q_abs64(c2) <= VS_POLY_C_MAX_Q28 && c3 <= VS_POLY_C_MAX_Q28) {
                /* Chebyshev's step from h = 0 (q'(0) = 1, q''(0) = 2 c2): -n0 - c2 n0^2, n0^2 < 2^20 Q28 */
                int64_t h = -n0 - q_rshr64(c2 * q_rshr64(n0 * n0, 28), 28);
                /* the polynomial's root to a quarter of the torque LSB over A1 or one LSB of D (tol,
                 * Q28 deg): a Newton step is the last when what it leaves is below it */
                const int64_t tol = 1 + (int64_t)((uint64_t)rcp >> (37u - s));   /* < 2^11; 1: D's LSB */
                bool ok = q_abs64(h) < VS_POLY_H_MAX_Q28;
                while (ok && it < VS_POLY_MAX_ITER) {
                    it++;
                    /* |c2|, |c3| <= 2^38 and |h| < 2^24 bound each product below 2^63 */
                    const int64_t s3 = q_rshr64(c3 * h, 28);                     /* c3 h, < 2^34 */
                    const int64_t u = c2 + s3;                                   /* c2 + c3 h */
                    const int64_t v = q_rshr64(u * h, 28);                       /* c2 h + c3 h^2 */
                    const int64_t q = n0 + h + q_rshr64(v * h, 28);              /* q(h), Q28 deg */
                    const int64_t qp = ((int64_t)1 << 28) + 2 * v + q_rshr64(s3 * h, 28);   /* q'(h) */
                    if (qp < ((int64_t)1 << 27) || qp >= ((int64_t)1 << 31) || q_abs64(q) > Q_INT32_MAX) {
                        ok = false;
                        break;
                    }
                    /* 1 / q' in Q15 from the 32-bit divider (within 2^-14): the iteration converges
                     * to q's root whatever the quotient's rounding, the rounding only slows it */
                    const uint32_t inv_q15 = 0x80000000u / (uint32_t)(qp >> 12);
                    const int64_t step = q_rshr64(q * inv_q15, 15);
                    h -= step;
                    if (q_abs64(h) >= VS_POLY_H_MAX_Q28) {
                        ok = false;
                    } else if (q_abs64(step) <= tol) {
                        break;
                    } else if (q_abs64(step) <= (tol << 12)) {
                        /* what the step leaves: q''/2 step^2 with q''/2 = c2 + 3 c3 h, and the
                         * quotient's 2^-13.9 of it (below tol / 4 here): done if below tol / 2 */
                        const int64_t as = q_abs64(step);
                        if (2 * q_rshr64(q_rshr64(q_abs64(u + 2 * s3) * as, 28) * as, 28) <= tol) {
                            break;
                        }
                    }
                }
                if (ok) {
                    it++;
                    evaluated = true;
                    /* |h| < 2^24: d0 + h within int32, clamped to +-2 deg as an int32; |x| <= x_sat
                     * <= 1 deg and |g (D - D~_{k-1})| < 2^25 keep X within +-1.2 deg */
                    const int32_t dh = (int32_t)(d0 + h);
                    d = dh < -(int32_t)D_LIM_Q28 ? -(int32_t)D_LIM_Q28 : (dh > (int32_t)D_LIM_Q28 ? (int32_t)D_LIM_Q28 : dh);
                    x_tau = x0 + q_rshr64(g_q30 * ((int64_t)d - d0), 30);
                    pt = vs_point_in(cfg, d, (int32_t)x_tau);
                    tau = torque_q16(cfg, &pt);
                    d_tau = d;
                    solved = q_abs64(tau - r_q16) <= VS_F_TOL_Q16;
                }
            }
        }
    }
    /* the bracketed solve, from the polynomial's point if it was evaluated, else from D~_{k-1};
     * its iterations counted after the polynomial's */
    if (!solved) {
        /* bracket: F' >= k1 (w + (1-w) g) >= k1 w, so |D~ - D~_{k-1}| <= |dtau| / (k1 w): the
         * reciprocal from the load (issue 12 item 4, second round: the division by k1 (w + (1-w) g)
         * was one of the solve's two or three 64-bit divisions). The wider end only moves where a step
         * beyond the bracket is clipped to; |dtau| >= 4 k1 w reaches the +-2 deg limit from anywhere */
        int64_t adtau = q_abs64(dtau);
        int64_t off = adtau < cfg->k1w_x4_q16 ? ((adtau * cfg->inv_k1w_q44) >> 32) + 1   /* < 2^63 */
                                              : 2 * D_LIM_Q28;
        /* the bracket's far end, d0 + dtau / F'_min, is not evaluated yet; a step beyond it goes onto
         * it once (issue 12: rejecting it as outside the open bracket left bisection alone) */
        const int32_t edge = (int32_t)q_clamp64(dir > 0 ? d0 + off : d0 - off, -D_LIM_Q28, D_LIM_Q28);
        bool edge_open = true;
        int32_t lo = d0, hi = edge;
        if (lo > hi) { int32_t t = lo; lo = hi; hi = t; }
        /* the first iteration is at D~_{k-1}, where x = x_{k-1} and F = -dtau is known already: its
         * evaluation is skipped (issue 12 item 4); the bracket [lo, hi] holds it as an end, and F'
         * and F'' there reuse the check's point */
        int64_t f = -dtau0;
        if (evaluated && d > lo && d < hi) {
            /* the polynomial's point, evaluated and inside the bracket: an end of it, and the
             * iterations go on from it (F' there from its point) */
            f = tau - r_q16;
            if (f > 0) { hi = d; } else { lo = d; }
        } else {
            pt = pt0;
            d = d0;
            d_tau = d0;
            x_tau = x0;
            tau = (int64_t)r_q16 - dtau0;
        }
        bool first = true;
        while (it < JFW_VS_MAX_ITER) {
            it++;
            if (d == edge) {
                edge_open = false;
            }
            if (!first) {
                x_tau = x0 + q_rshr64(g_q30 * ((int64_t)d - d0), 30);                /* < 2^32 */
                pt = vs_point(cfg, d, x_tau);
                tau = torque_q16(cfg, &pt);
                d_tau = d;
                f = tau - r_q16;
                if (f > 0) { hi = d; } else if (f < 0) { lo = d; } else {
                    break;
                }
                /* |F| of one torque LSB: D is within 1 / F' (~7 LSB of Q28 at Table II) of the root,
                 * F's own staircase at Q16; the iterations beyond it only bisect that step (issue 12) */
                if (q_abs64(f) <= VS_F_TOL_Q16) {
                    break;
                }
            }
            int64_t dn;
            int64_t fp = slope_q16(cfg, &pt, g_q24);                          /* F', Nm/deg Q16 */
            if (fp < 1) {
                fp = 1;
            }
            if (q_abs64(f) < ((int64_t)1 << 33)) {
                int64_t n = q_div_s64(q_lsh64(f, 28), fp);                   /* Newton step, Q28 */
                dn = d - n;
                if (q_abs64(n) < CHEB_N_MAX_Q28) {
                    /* Chebyshev's third-order step D - n - F'' n^2 / (2 F'), n = F / F' (issue 12
                     * item 4): the cubic's curvature left ~2 Newton steps per solve on Fig. 6, this
                     * removes most of the second. n^2 < 2^20 Q28, times F'' (< 2^39 Q16) < 2^59,
                     * Nm Q44, / F' Q16 -> Q28 */
                    int64_t n2 = q_rshr64(n * n, 28);
                    /* n2 = 0 (|n| < 2^13.5: a step after the first, mostly) makes c 0: F'' is not
                     * evaluated (issue 12 item 4, fourth round) */
                    int64_t c = n2 == 0 ? 0 : q_rshr64(n2 * curvature_q16(cfg, &pt, g_q24), 1);
                    if (q_abs64(c) >= fp) {               /* else the quotient is 0: no division */
                        dn -= q_div_s64(c, fp);
                    }
                }
            } else {
                dn = lo + ((int64_t)hi - lo) / 2;
            }
            if (edge_open && ((dir > 0 && dn >= edge) || (dir < 0 && dn <= edge))) {
                dn = edge;                            /* onto the far end, evaluated next */
            } else if (!(dn > lo && dn < hi)) {
                dn = lo + ((int64_t)hi - lo) / 2;     /* left the bracket */
            }
            if (dn == d) {
                break;
            }
            d = (int32_t)dn;                          /* in [lo, hi]: int32 */
            first = false;
        }
    }
    if (iterations) {
        *iterations = (uint8_t)it;         /* once, not per iteration (issue 12 item 4) */
    }
    /* x of eq. (16) at the accepted D: the last evaluation's unless the loop ran out */
    const int64_t x1 = d_tau == d ? x_tau : x0 + q_rshr64(g_q30 * ((int64_t)d - d0), 30);
    *x_q28 = (int32_t)q_clamp64(x1, -(int64_t)cfg->x_sat_q28, (int64_t)cfg->x_sat_q28);
    *delta_q28 = d;
    if (kept) {
        /* the last evaluation was at (d, x1) unless the loop ran out or x1 was clamped */
        if (d_tau != d || *x_q28 != x1) {
            pt = vs_point(cfg, d, *x_q28);
            tau = torque_q16(cfg, &pt);
        }
        kept->tau_q16 = tau;
        kept->k3d2_q14 = pt.k3d2;
        kept->k3x2_q14 = pt.k3x2;
    }
    return *delta_q28;
}
