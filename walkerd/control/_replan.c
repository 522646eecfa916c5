/* The compiled hot path of a replan (issue 13): the loops of Algorithm 1's arithmetic over
 * small arrays, where a numpy call costs more than the numbers it computes.
 *
 * walkerd.control.trajectory and walkerd.control.algorithm1 call these; they hold the
 * equations' meaning and their docstrings; tests/control/test_replan_kernel.py checks
 * every function against a numpy transcription of the equations.
 *
 * Determinism: plain IEEE double arithmetic in the order written, no fused multiply-add
 * (built with -ffp-contract=off, see setup.py) and no -ffast-math: the same inputs give the
 * same bits on every call. Units are SI throughout (m, s, rad, N, N m).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* PyArg "O&" converters: a C-contiguous buffer of float64 (format "d", native order), read
 * only (doubles_in) or writable (doubles_out); anything else (another dtype, a strided
 * view, a read-only output) is refused with a Python error, never reinterpreted. The
 * buffer is released by the caller, or by PyArg_ParseTuple if a later argument fails. */
static int float64_format(const Py_buffer *view) {
    const char *f = view->format;
    if (f == NULL || view->itemsize != (Py_ssize_t)sizeof(double)) return 0;
#if PY_LITTLE_ENDIAN
    const char native = '<';
#else
    const char native = '>';
#endif
    if (*f == '@' || *f == '=' || *f == native) f++;
    return f[0] == 'd' && f[1] == '\0';
}

static int doubles_buffer(PyObject *obj, Py_buffer *view, int flags) {
    if (PyObject_GetBuffer(obj, view, flags | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return 0;
    if (!float64_format(view)) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_TypeError, "a C-contiguous float64 array expected");
        return 0;
    }
    return Py_CLEANUP_SUPPORTED;
}

static int doubles_in(PyObject *obj, void *view) {
    if (obj == NULL) {
        PyBuffer_Release((Py_buffer *)view);
        return 1;
    }
    return doubles_buffer(obj, (Py_buffer *)view, PyBUF_SIMPLE);
}

static int doubles_out(PyObject *obj, void *view) {
    if (obj == NULL) {
        PyBuffer_Release((Py_buffer *)view);
        return 1;
    }
    return doubles_buffer(obj, (Py_buffer *)view, PyBUF_WRITABLE);
}

/* numpy's fmin and fmax: the other number when one is NaN (inline: libm's are calls). */
static inline double nan_min(double a, double b) { return (b < a || a != a) ? b : a; }
static inline double nan_max(double a, double b) { return (b > a || a != a) ? b : a; }

/* The buffer holds count * per doubles (count >= 0, per >= 1, the product computed without
 * overflow: a count from Python is never trusted), or a Python error. */
static int doubles(Py_buffer *view, Py_ssize_t count, Py_ssize_t per, const char *what) {
    if (count < 0 || per < 1 || count > PY_SSIZE_T_MAX / (Py_ssize_t)sizeof(double) / per) {
        PyErr_Format(PyExc_ValueError, "%s: %zd x %zd doubles is not a size", what, count, per);
        return 0;
    }
    const Py_ssize_t n = count * per;
    if (view->len != n * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "%s: %zd doubles expected, %zd bytes given", what, n,
                     view->len);
        return 0;
    }
    return 1;
}

/* At least one quadrature node, or a Python error. */
static int quadrature_nodes(Py_ssize_t q) {
    if (q < 1) {
        PyErr_Format(PyExc_ValueError, "q: %zd quadrature nodes (at least 1)", q);
        return 0;
    }
    return 1;
}

/* The fit of fit() on plain arrays: bc (6, 2), H (6, 6), c (2, 6), d (6, 5). */
static void fit_of(const double *bc, const double *H, double tf, double *c, double *d) {
    /* the weight of each condition in tau units: positions as they are, velocities
     * times tf, accelerations times tf^2 */
    const double scale[6] = {1.0, tf, tf * tf, 1.0, tf, tf * tf};
    const double inv = 1.0 / tf;
    for (int j = 0; j < 2; j++) {
        double inv_k = 1.0; /* tf^-k */
        for (int k = 0; k < 6; k++) {
            double acc = 0.0;
            for (int h = 0; h < 6; h++) acc += H[6 * h + k] * (bc[2 * h + j] * scale[h]);
            c[6 * j + k] = acc * inv_k;
            inv_k *= inv;
        }
        for (int order = 1; order <= 3; order++) {
            double *row = d + 5 * (3 * j + order - 1);
            for (int k = 0; k < 5; k++) {
                const int power = k + order; /* d^order/dt^order of t^power: t^k */
                double factor = 1.0;
                for (int f = 0; f < order; f++) factor *= (double)(power - f);
                row[k] = power <= 5 ? factor * c[6 * j + power] : 0.0;
            }
        }
    }
}

/* fit(rows, hermite, tf, coeffs, deriv): eq. (15) in closed form, the quintic through the
 * boundary conditions rows (6, 2) = (p_0, d_0, a_0, p_f, d_f, a_f) in time tf (s), by the
 * quintic Hermite basis hermite (6, 6) on tau = t / tf (row h: the coefficients of tau^0..5
 * of the basis polynomial of condition h). Writes coeffs (2, 6), of t^0..t^5 per flat
 * output, and deriv (6, 5), the coefficients of t^0..t^4 of the first three derivatives of
 * each flat output (FlatTrajectory.deriv) by the power rule. */
static PyObject *fit(PyObject *self, PyObject *args) {
    Py_buffer rows, hermite, coeffs, deriv;
    double tf;
    if (!PyArg_ParseTuple(args, "O&O&dO&O&", doubles_in, &rows, doubles_in, &hermite, &tf,
                          doubles_out, &coeffs, doubles_out, &deriv)) return NULL;
    PyObject *result = NULL;
    if (doubles(&rows, 12, 1, "rows") && doubles(&hermite, 36, 1, "hermite") &&
        doubles(&coeffs, 12, 1, "coeffs") && doubles(&deriv, 30, 1, "deriv")) {
        fit_of(rows.buf, hermite.buf, tf, coeffs.buf, deriv.buf);
        Py_INCREF(Py_None);
        result = Py_None;
    }
    PyBuffer_Release(&rows);
    PyBuffer_Release(&hermite);
    PyBuffer_Release(&coeffs);
    PyBuffer_Release(&deriv);
    return result;
}

/* The quartics of speed_quartic: out (5 q) = gram (5 q, 25) @ vec(B B^T), B (5, 2) the
 * boundary vectors (p_f - p_0, d_0, d_f, a_0, a_f) of the conditions bc (6, 2). */
static void quartic_of(const double *bc, const double *g, double *o, Py_ssize_t q) {
    const double b[10] = {bc[6] - bc[0], bc[7] - bc[1], bc[2], bc[3], bc[8],
                          bc[9], bc[4], bc[5], bc[10], bc[11]};
    double bb[25];
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < 5; j++) bb[5 * i + j] = b[2 * i] * b[2 * j] + b[2 * i + 1] * b[2 * j + 1];
    for (Py_ssize_t row = 0; row < 5 * q; row++) {
        const double *gr = g + 25 * row;
        double acc = 0.0;
        for (int k = 0; k < 25; k++) acc += gr[k] * bb[k];
        o[row] = acc;
    }
}

/* Eq. (16)'s cost of one duration tf (s): sum_i w_i (sqrt(max(P_i(tf), 0)) / tf - v0)^2 over
 * the q quadrature nodes, P_i the quartic of node i (c: 5 rows of q). */
static double tf_cost(const double *c, const double *w, Py_ssize_t q, double tf, double v0) {
    double acc = 0.0;
    for (Py_ssize_t i = 0; i < q; i++) {
        double sq = tf * c[4 * q + i]; /* Horner: q0 + tf (q1 + tf (q2 + ...)) */
        sq += c[3 * q + i];
        sq *= tf;
        sq += c[2 * q + i];
        sq *= tf;
        sq += c[q + i];
        sq *= tf;
        sq += c[i];
        if (sq < 0.0) sq = 0.0;
        double e = sqrt(sq) / tf - v0;
        acc += (e * e) * w[i];
    }
    return acc;
}

/* speed_quartic(rows, gram, out, q): eq. (16)'s |dP/dtau|^2 at each of q quadrature nodes
 * as a quartic in t_f. rows (6, 2): the boundary conditions (p_0, d_0, a_0, p_f, d_f, a_f);
 * B (5, 2) = (p_f - p_0, d_0, d_f, a_0, a_f); gram (5 q, 25); out (5 q) = gram @ vec(B B^T). */
static PyObject *speed_quartic(PyObject *self, PyObject *args) {
    Py_buffer rows, gram, out;
    Py_ssize_t q;
    if (!PyArg_ParseTuple(args, "O&O&O&n", doubles_in, &rows, doubles_in, &gram, doubles_out,
                          &out, &q)) return NULL;
    PyObject *result = NULL;
    if (quadrature_nodes(q) && doubles(&rows, 12, 1, "rows") && doubles(&gram, q, 125, "gram") &&
        doubles(&out, q, 5, "out")) {
        quartic_of(rows.buf, gram.buf, out.buf, q);
        Py_INCREF(Py_None);
        result = Py_None;
    }
    PyBuffer_Release(&rows);
    PyBuffer_Release(&gram);
    PyBuffer_Release(&out);
    return result;
}

/* tf_costs(quartic, weights, tfs, v0, out, q, n) -> int: eq. (16) for each of n durations
 * (s): J = sum_i weights_i (sqrt(max(P_i(t_f), 0)) / t_f - v0)^2, P_i the quartic of node i
 * (5, q). Returns the index of the least J (the first of equals), or -1 if any J is not
 * finite. */
static PyObject *tf_costs(PyObject *self, PyObject *args) {
    Py_buffer quartic, weights, tfs, out;
    double v0;
    Py_ssize_t q, n;
    if (!PyArg_ParseTuple(args, "O&O&O&dO&nn", doubles_in, &quartic, doubles_in, &weights,
                          doubles_in, &tfs, &v0, doubles_out, &out, &q, &n))
        return NULL;
    PyObject *result = NULL;
    if (quadrature_nodes(q) && doubles(&quartic, q, 5, "quartic") && doubles(&weights, q, 1, "weights") &&
        doubles(&tfs, n, 1, "tfs") && doubles(&out, n, 1, "out")) {
        const double *c = quartic.buf, *w = weights.buf, *t = tfs.buf;
        double *j = out.buf;
        Py_ssize_t best = -1;
        int finite = 1;
        for (Py_ssize_t k = 0; k < n; k++) {
            const double acc = tf_cost(c, w, q, t[k], v0);
            j[k] = acc;
            if (!isfinite(acc)) finite = 0;
            else if (best < 0 || acc < j[best]) best = k;
        }
        result = PyLong_FromSsize_t(finite ? best : -1);
    }
    PyBuffer_Release(&quartic);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&tfs);
    PyBuffer_Release(&out);
    return result;
}

/* warm_tf(rows, gram, weights, ratios, hint, v0, quartic, q, n) -> int: the warm start of
 * (16)'s search in one call: speed_quartic of the conditions rows (6, 2) into quartic (5, q),
 * then tf_costs of the n durations hint * ratios[k] (s), each the product as numpy's
 * hint * ratios has it. Returns the index of the least cost (the first of equals), or -1 if
 * a cost is not finite. */
static PyObject *warm_tf(PyObject *self, PyObject *args) {
    Py_buffer rows, gram, weights, ratios, quartic;
    double hint, v0;
    Py_ssize_t q, n;
    if (!PyArg_ParseTuple(args, "O&O&O&O&ddO&nn", doubles_in, &rows, doubles_in, &gram,
                          doubles_in, &weights, doubles_in, &ratios, &hint, &v0, doubles_out,
                          &quartic, &q, &n))
        return NULL;
    PyObject *result = NULL;
    if (quadrature_nodes(q) && doubles(&rows, 12, 1, "rows") && doubles(&gram, q, 125, "gram") &&
        doubles(&weights, q, 1, "weights") && doubles(&ratios, n, 1, "ratios") &&
        doubles(&quartic, q, 5, "quartic")) {
        const double *c = quartic.buf, *w = weights.buf, *r = ratios.buf;
        quartic_of(rows.buf, gram.buf, quartic.buf, q);
        Py_ssize_t best = -1;
        double least = 0.0;
        int finite = 1;
        for (Py_ssize_t k = 0; k < n; k++) {
            const double acc = tf_cost(c, w, q, hint * r[k], v0);
            if (!isfinite(acc)) finite = 0;
            else if (best < 0 || acc < least) {
                best = k;
                least = acc;
            }
        }
        result = PyLong_FromSsize_t(finite ? best : -1);
    }
    PyBuffer_Release(&rows);
    PyBuffer_Release(&gram);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&ratios);
    PyBuffer_Release(&quartic);
    return result;
}

/* warm_fit(x0, y0, v0, w0, xf, yf, c0, s0, cf, sf, hint, hermite, gram, weights, ratios,
 * scratch, coeffs, deriv, q, n) -> int: a replan's trajectory when the warm start of (16)'s
 * search settles, in one call. From the start (x0, y0) (m), speeds v0 (m/s), w0 (rad/s), the
 * end (xf, yf) and the cos and sin of the start and end headings (c0, s0, cf, sf): the
 * boundary conditions (14) as Boundary.from_states makes them (written to scratch[0:12], the
 * same products in the same order); warm_tf on them (the quartic in scratch[12:12 + 5 q]);
 * when the least cost's index k lies inside (0 < k < n - 1), the fit (15) in
 * t_f = hint * ratios[k] (s) into coeffs (2, 6) and deriv (6, 5). Returns k, or -1 if a cost
 * is not finite (coeffs and deriv are written only for an inside k). */
static PyObject *warm_fit(PyObject *self, PyObject *args) {
    Py_buffer hermite, gram, weights, ratios, scratch, coeffs, deriv;
    double x0, y0, v, wz, xf, yf, c0, s0, cf, sf, hint;
    Py_ssize_t q, n;
    if (!PyArg_ParseTuple(args, "dddddddddddO&O&O&O&O&O&O&nn", &x0, &y0, &v, &wz, &xf, &yf,
                          &c0, &s0, &cf, &sf, &hint, doubles_in, &hermite, doubles_in, &gram,
                          doubles_in, &weights, doubles_in, &ratios, doubles_out, &scratch,
                          doubles_out, &coeffs, doubles_out, &deriv, &q, &n))
        return NULL;
    PyObject *result = NULL;
    if (quadrature_nodes(q) && doubles(&hermite, 36, 1, "hermite") &&
        doubles(&gram, q, 125, "gram") && doubles(&weights, q, 1, "weights") &&
        doubles(&ratios, n, 1, "ratios") && doubles(&scratch, 5 * q + 12, 1, "scratch") &&
        doubles(&coeffs, 12, 1, "coeffs") && doubles(&deriv, 30, 1, "deriv")) {
        const double *w = weights.buf, *r = ratios.buf;
        double *bc = scratch.buf, *c = bc + 12;
        /* flatness.state_to_flat(theta, v, w, 0.0) = (v c, 0 c - v s w, v s, 0 s + v c w) at
         * both ends (the end at the start's speed, not turning), in the rows
         * (p_0, d_0, a_0, p_f, d_f, a_f) of (x, y) */
        bc[0] = x0;
        bc[1] = y0;
        bc[2] = v * c0;
        bc[3] = v * s0;
        bc[4] = 0.0 * c0 - v * s0 * wz;
        bc[5] = 0.0 * s0 + v * c0 * wz;
        bc[6] = xf;
        bc[7] = yf;
        bc[8] = v * cf;
        bc[9] = v * sf;
        bc[10] = 0.0 * cf - v * sf * 0.0;
        bc[11] = 0.0 * sf + v * cf * 0.0;
        quartic_of(bc, gram.buf, c, q);
        Py_ssize_t best = -1;
        double least = 0.0;
        int finite = 1;
        for (Py_ssize_t k = 0; k < n; k++) {
            const double acc = tf_cost(c, w, q, hint * r[k], v);
            if (!isfinite(acc)) finite = 0;
            else if (best < 0 || acc < least) {
                best = k;
                least = acc;
            }
        }
        if (!finite) best = -1;
        if (0 < best && best < n - 1) fit_of(bc, hermite.buf, hint * r[best], coeffs.buf, deriv.buf);
        result = PyLong_FromSsize_t(best);
    }
    PyBuffer_Release(&hermite);
    PyBuffer_Release(&gram);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&ratios);
    PyBuffer_Release(&scratch);
    PyBuffer_Release(&coeffs);
    PyBuffer_Release(&deriv);
    return result;
}

/* candidate_stats(deriv, u, u1, u2, out, N, S, clip, tf, F, M, m, I, b, r): Algorithm 1's
 * test quantities for N candidates over S window samples each.
 *
 * deriv (6, 5): the power-basis coefficients of (y1', y1'', y1''', y2', y2'', y2''') in t
 * (FlatTrajectory.deriv); u, u1, u2 (N, S): the time transform (18)-(19) and its first two
 * derivatives. Per sample: (11) the speeds of the unscaled trajectory at u, (20) scaled by
 * u' and u'', (9) the contact forces T_r, T_l = (common -+ diff) / 2 for push F (N) and yaw
 * moment M (N m), (21) p = min(T_r, T_l) / F (numpy's minimum: NaN if either is). clip:
 * samples with u > tf lie outside the plan and are left out of the tests (as p = +inf,
 * v = |w| = -inf).
 * out (6, N): the minimum p, the maximum v (m/s) and |w| (rad/s) over the window, NaN
 * samples skipped (numpy's fmin/fmax); the gains K_r, K_l (N m s/rad) of (12)-(13) and p at
 * t = 0 (sample 0). */
static PyObject *candidate_stats(PyObject *self, PyObject *args) {
    Py_buffer deriv, ub, u1b, u2b, out;
    Py_ssize_t N, S;
    int clip;
    double tf, F, M, m, I, b, r;
    if (!PyArg_ParseTuple(args, "O&O&O&O&O&nnpddddddd", doubles_in, &deriv, doubles_in, &ub,
                          doubles_in, &u1b, doubles_in, &u2b, doubles_out, &out, &N, &S,
                          &clip, &tf, &F, &M, &m, &I, &b, &r))
        return NULL;
    PyObject *result = NULL;
    if (N < 0 || S < 1) {
        PyErr_SetString(PyExc_ValueError, "N >= 0 candidates of S >= 1 samples expected");
    } else if (doubles(&deriv, 30, 1, "deriv") && doubles(&ub, N, S, "u") &&
               doubles(&u1b, N, S, "u1") && doubles(&u2b, N, S, "u2") &&
               doubles(&out, N, 6, "out")) {
        const double *c = deriv.buf, *U = ub.buf, *U1 = u1b.buf, *U2 = u2b.buf;
        double *o = out.buf;
        for (Py_ssize_t i = 0; i < N; i++) {
            double p_min = 0.0, v_max = 0.0, w_max = 0.0;
            for (Py_ssize_t k = 0; k < S; k++) {
                const Py_ssize_t at = i * S + k;
                const double t = U[at], t2 = t * t, t3 = t2 * t, t4 = t2 * t2;
                double d[6];
                for (int row = 0; row < 6; row++) {
                    const double *cr = c + 5 * row;
                    d[row] = cr[0] + cr[1] * t + cr[2] * t2 + cr[3] * t3 + cr[4] * t4;
                }
                const double a1 = d[0], a2 = d[1], a3 = d[2], b1 = d[3], b2 = d[4], b3 = d[5];
                /* (11) */
                const double v2 = a1 * a1 + b1 * b1;
                const double v = sqrt(v2);
                const double w = (a1 * b2 - b1 * a2) / v2;
                const double v_dot = (a1 * a2 + b1 * b2) / v;
                const double w_dot = (a1 * b3 - b1 * a3) / v2 - 2.0 * v_dot * w / v;
                /* (20) */
                const double s1 = U1[at], s2 = U2[at], s1sq = s1 * s1;
                const double vs = s1 * v, ws = s1 * w;
                const double vs_dot = s1sq * v_dot + s2 * v;
                const double ws_dot = s1sq * w_dot + s2 * w;
                /* (9), (21) */
                const double common = F - m * vs_dot;
                const double diff = M != 0.0 ? (I * ws_dot - M) / b : I * ws_dot / b;
                /* numpy's minimum (NaN if either is) of T_r, T_l, then (21) */
                const double T_r = 0.5 * (common - diff), T_l = 0.5 * (common + diff);
                const double T_min = (T_r < T_l || T_r != T_r) ? T_r : T_l;
                const double p = T_min / F;
                const int inside = !clip || t <= tf;
                const double pk = inside ? p : INFINITY;
                const double vk = inside ? vs : -INFINITY;
                const double wk = inside ? fabs(ws) : -INFINITY;
                if (k == 0) {
                    /* (12)-(13): K = T r / wheel speed (8) */
                    o[3 * N + i] = T_r * r / ((vs + b * ws) / r);
                    o[4 * N + i] = T_l * r / ((vs - b * ws) / r);
                    o[5 * N + i] = p;
                    p_min = pk;
                    v_max = vk;
                    w_max = wk;
                } else {
                    p_min = nan_min(p_min, pk);
                    v_max = nan_max(v_max, vk);
                    w_max = nan_max(w_max, wk);
                }
            }
            o[i] = p_min;
            o[N + i] = v_max;
            o[2 * N + i] = w_max;
        }
        Py_INCREF(Py_None);
        result = Py_None;
    }
    PyBuffer_Release(&deriv);
    PyBuffer_Release(&ub);
    PyBuffer_Release(&u1b);
    PyBuffer_Release(&u2b);
    PyBuffer_Release(&out);
    return result;
}

/* nearest(xs, ys, lo, hi, x, y) -> (i, d2): the sample of xs[lo:hi], ys[lo:hi] (the route
 * line's coordinates, m) nearest the point (x, y): its index i in the slice and its squared
 * distance d2 = (xs - x)^2 + (ys - y)^2 (m^2), as numpy's argmin of that array has them: the
 * first of equals, and the first NaN if there is one. hi past the end is the end (as a
 * slice's); a negative lo or an empty range (lo >= hi, a negative hi too) is a ValueError. */
static PyObject *nearest(PyObject *self, PyObject *args) {
    Py_buffer xb, yb;
    Py_ssize_t lo, hi;
    double x, y;
    if (!PyArg_ParseTuple(args, "O&O&nndd", doubles_in, &xb, doubles_in, &yb, &lo, &hi, &x, &y))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t n = xb.len / (Py_ssize_t)sizeof(double);
    if (hi > n) hi = n;
    if (yb.len != xb.len) {
        PyErr_SetString(PyExc_ValueError, "xs and ys: as many doubles expected");
    } else if (lo < 0 || lo >= hi) {
        PyErr_Format(PyExc_ValueError, "nearest: empty slice %zd:%zd of %zd samples", lo, hi, n);
    } else {
        const double *xs = xb.buf, *ys = yb.buf;
        Py_ssize_t best = 0;
        double best_d2 = 0.0;
        for (Py_ssize_t k = lo; k < hi; k++) {
            const double dx = xs[k] - x, dy = ys[k] - y;
            const double d2 = dx * dx + dy * dy;
            if (d2 != d2) { /* numpy's argmin: the first NaN */
                best = k - lo;
                best_d2 = d2;
                break;
            }
            if (k == lo || d2 < best_d2) {
                best = k - lo;
                best_d2 = d2;
            }
        }
        result = Py_BuildValue("nd", best, best_d2);
    }
    PyBuffer_Release(&xb);
    PyBuffer_Release(&yb);
    return result;
}

static PyMethodDef methods[] = {
    {"fit", fit, METH_VARARGS,
     "fit(rows, hermite, tf, coeffs, deriv): eq. (15), written to coeffs and deriv."},
    {"speed_quartic", speed_quartic, METH_VARARGS,
     "speed_quartic(rows, gram, out, q): eq. (16)'s speed quartics, written to out."},
    {"tf_costs", tf_costs, METH_VARARGS,
     "tf_costs(quartic, weights, tfs, v0, out, q, n) -> index of the least cost, or -1."},
    {"warm_tf", warm_tf, METH_VARARGS,
     "warm_tf(rows, gram, weights, ratios, hint, v0, quartic, q, n) -> index, or -1."},
    {"warm_fit", warm_fit, METH_VARARGS,
     "warm_fit(x0, y0, v0, w0, xf, yf, c0, s0, cf, sf, hint, hermite, gram, weights, ratios,"
     " scratch, coeffs, deriv, q, n) -> index, or -1."},
    {"candidate_stats", candidate_stats, METH_VARARGS,
     "candidate_stats(deriv, u, u1, u2, out, N, S, clip, tf, F, M, m, I, b, r)."},
    {"nearest", nearest, METH_VARARGS,
     "nearest(xs, ys, lo, hi, x, y) -> (index in xs[lo:hi], squared distance)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_replan",
    "The compiled hot path of a replan (walkerd/control/_replan.c).", -1, methods,
};

PyMODINIT_FUNC PyInit__replan(void) { return PyModule_Create(&module); }
