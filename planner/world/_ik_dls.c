/* The damped-least-squares IK descent of planner/world/ik.py (`IK.local`), compiled.
 *
 * One kernel: for each of N targets, run the descent `IK.local` runs through pinocchio
 * (same error, same Jacobian, same stopping rules, same limit handling), on a serial
 * chain of 1-DoF revolute joints passed in as arrays read from the pinocchio model
 * (planner/robot/kinematics.py `Chain`): no robot is named here.
 *
 * Why C: one iteration is ~3 us of kinematics and ~25 us of Python and numpy calls
 * around it; here it is ~1 us in all.
 *
 * The SE(3) log and its Jacobian follow pinocchio's log3 / log6 / Jlog3 / Jlog6
 * (pinocchio/src/spatial/log.hxx, pin 4.x) branch for branch, so results agree with
 * the pinocchio descent to rounding (1e-15 a step; the descent can amplify that).
 *
 * Python signature (all arrays float64 C-contiguous except ok, uint8):
 *   descend(chain, n, last, limits, targets, Q, ok, max_iters, stall_iters,
 *           pos_tol, rot_tol, damping, stall_gain, step_cap) -> iterations run (int)
 *   chain   : n * 15 + 12 doubles: per joint its placement in the parent joint
 *             (R0 3x3 row-major, p0 3 [m]) and its unit axis (3), then the frame's
 *             placement in joint `last` (R 3x3 row-major, p 3 [m])
 *   last    : the frame's parent joint (1-based; joints after it do not move the frame)
 *   limits  : 2 n doubles, lower then upper [rad]
 *   targets : N * 16 doubles, (N, 4, 4) frame poses in the robot base frame
 *   Q       : N * n doubles, start configurations in, results out [rad]
 *   ok      : N bytes out, 1 where the descent converged
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NMAX 16
#define EPS 2.220446049250313080847e-16
#define PI_VALUE 3.14159265358979323846

typedef struct {
    int n, last, max_iters, stall_iters;
    double pos_tol, rot_tol, damping, stall_gain, step_cap;
    double prec2, prec3; /* pinocchio's TaylorSeriesExpansion precision<2>, <3> */
    const double *chain, *lo, *hi;
} Spec;

static void mm3(const double *A, const double *B, double *C) /* C = A B */
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

static void mv3(const double *A, const double *v, double *out) /* out = A v */
{
    for (int i = 0; i < 3; i++)
        out[i] = A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2];
}

static void mtv3(const double *A, const double *v, double *out) /* out = A^T v */
{
    for (int i = 0; i < 3; i++)
        out[i] = A[i] * v[0] + A[3 + i] * v[1] + A[6 + i] * v[2];
}

static void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void add_skew(const double *v, double *M) /* M += [v]x (pinocchio addSkew) */
{
    M[1] -= v[2];
    M[2] += v[1];
    M[3] += v[2];
    M[5] -= v[0];
    M[6] -= v[1];
    M[7] += v[0];
}

/* Frame pose (R row-major, p) in the base frame and its LOCAL Jacobian J (6 x n,
 * row-major) at q. */
static void fk_jacobian(const Spec *s, const double *q, double *R, double *p, double *J)
{
    double Rc[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, pc[3] = {0, 0, 0}, T[9], v[3];
    double org[NMAX][3], z[NMAX][3];
    const int n = s->n, last = s->last;
    for (int j = 0; j < last; j++) {
        const double *R0 = s->chain + 15 * j, *p0 = R0 + 9, *a = R0 + 12;
        mv3(Rc, p0, v);
        pc[0] += v[0], pc[1] += v[1], pc[2] += v[2];
        mm3(Rc, R0, T);
        memcpy(org[j], pc, sizeof pc);
        mv3(T, a, z[j]);
        /* Rodrigues: the rotation by q about the unit axis a */
        const double sj = sin(q[j]), cj = cos(q[j]), c1 = 1.0 - cj;
        const double Rq[9] = {
            cj + c1 * a[0] * a[0],        c1 * a[0] * a[1] - sj * a[2], c1 * a[0] * a[2] + sj * a[1],
            c1 * a[0] * a[1] + sj * a[2], cj + c1 * a[1] * a[1],        c1 * a[1] * a[2] - sj * a[0],
            c1 * a[0] * a[2] - sj * a[1], c1 * a[1] * a[2] + sj * a[0], cj + c1 * a[2] * a[2]};
        mm3(T, Rq, Rc);
    }
    const double *tR = s->chain + 15 * n, *tp = tR + 9;
    mv3(Rc, tp, v);
    p[0] = pc[0] + v[0], p[1] = pc[1] + v[1], p[2] = pc[2] + v[2];
    mm3(Rc, tR, R);
    for (int j = 0; j < n; j++) {
        double lin[3] = {0, 0, 0}, ang[3] = {0, 0, 0};
        if (j < last) {
            double d[3] = {p[0] - org[j][0], p[1] - org[j][1], p[2] - org[j][2]}, c[3];
            cross3(z[j], d, c);
            mtv3(R, c, lin);
            mtv3(R, z[j], ang);
        }
        for (int i = 0; i < 3; i++) {
            J[i * n + j] = lin[i];
            J[(i + 3) * n + j] = ang[i];
        }
    }
}

/* pinocchio internal::compute_theta_axis<i0> */
static void theta_axis(int i0, double val, const double *R, double *angle, double *axis)
{
    const int i1 = (i0 + 1) % 3, i2 = (i0 + 2) % 3;
    const double s = sqrt(val + EPS + EPS * EPS) * (R[3 * i2 + i1] >= R[3 * i1 + i2] ? 1.0 : -1.0);
    axis[i0] = s / 2.0;
    axis[i1] = 1.0 / (2.0 * s) * (R[3 * i1 + i0] + R[3 * i0 + i1]);
    axis[i2] = 1.0 / (2.0 * s) * (R[3 * i2 + i0] + R[3 * i0 + i2]);
    const double w = 1.0 / (2.0 * s) * (R[3 * i2 + i1] - R[3 * i1 + i2]);
    const double an = sqrt(dot3(axis, axis));
    *angle = 2.0 * atan2(an, w);
    axis[0] /= an, axis[1] /= an, axis[2] /= an;
}

/* pinocchio log3 (renormalises R first): rotation vector w, angle theta */
static void log3(const Spec *s, const double *Rin, double *w, double *theta)
{
    double R[9], c0[3], c1[3], c2[3];
    const double n0 = sqrt(Rin[0] * Rin[0] + Rin[3] * Rin[3] + Rin[6] * Rin[6]);
    const double n1 = sqrt(Rin[1] * Rin[1] + Rin[4] * Rin[4] + Rin[7] * Rin[7]);
    for (int i = 0; i < 3; i++) c0[i] = Rin[3 * i] / n0, c1[i] = Rin[3 * i + 1] / n1;
    cross3(c0, c1, c2);
    cross3(c1, c2, c0);
    for (int i = 0; i < 3; i++) R[3 * i] = c0[i], R[3 * i + 1] = c1[i], R[3 * i + 2] = c2[i];
    const double tr = R[0] + R[4] + R[8];
    const double cv = (tr - 1.0) / 2.0;
    const double prec = s->prec2;
    if (cv >= -1.0 + prec) {
        const double ae = sqrt(2.0 * (1.0 - cv) + EPS * EPS);
        const double th = tr <= 3.0 - prec ? (tr >= -1.0 + prec ? acos(cv) : PI_VALUE - ae) : ae;
        const double a[3] = {0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])};
        const double a2 = dot3(a, a);
        const double t = th >= prec ? th / sin(th) : 1.0 + a2 / 6.0 + a2 * a2 * 3.0 / 40.0;
        *theta = th;
        w[0] = t * a[0], w[1] = t * a[1], w[2] = t * a[2];
    } else {
        const double v0 = 2.0 * R[0] - tr + 1.0, v1 = 2.0 * R[4] - tr + 1.0, v2 = 2.0 * R[8] - tr + 1.0;
        const int k = v0 >= v1 ? (v0 >= v2 ? 0 : 2) : (v1 >= v2 ? 1 : 2);
        double axis[3], th;
        theta_axis(k, k == 0 ? v0 : (k == 1 ? v1 : v2), R, &th, axis);
        *theta = th;
        w[0] = th * axis[0], w[1] = th * axis[1], w[2] = th * axis[2];
    }
}

/* pinocchio log6 of (R, p): twist e = (v, w) */
static void log6(const Spec *s, const double *R, const double *p, double *e)
{
    const double a[3] = {0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])};
    const double t2 = dot3(a, a), tr = R[0] + R[4] + R[8];
    double w[3], th, alpha, beta, wxp[3];
    log3(s, R, w, &th);
    const double st = sin(th), ct = cos(th);
    if (tr >= 3.0 - s->prec2) {
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0;
        beta = 1.0 / 12.0 + t2 / 720.0;
    } else {
        alpha = th * st / (2.0 * (1.0 - ct));
        beta = 1.0 / (th * th) - st / (2.0 * th * (1.0 - ct));
    }
    cross3(w, p, wxp);
    const double bwp = beta * dot3(w, p);
    for (int i = 0; i < 3; i++) {
        e[i] = alpha * p[i] - 0.5 * wxp[i] + bwp * w[i];
        e[i + 3] = w[i];
    }
}

/* pinocchio Jlog6 of (R, p): L (6 x 6, row-major) */
static void jlog6(const Spec *s, const double *R, const double *p, double *L)
{
    double w[3], t, A[9], C[9], B[9];
    log3(s, R, w, &t);
    const double st = sin(t), ct = cos(t), t2 = t * t;
    /* Jlog3 */
    double alpha, diag;
    if (t < s->prec3) {
        alpha = 1.0 / 12.0 + t * t / 720.0;
        diag = 0.5 * (2.0 - t * t / 6.0);
    } else {
        const double st_1mct = st / (1.0 - ct);
        alpha = 1.0 / (t * t) - st_1mct / (2.0 * t);
        diag = 0.5 * (t * st_1mct);
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) A[3 * i + j] = alpha * w[i] * w[j] + (i == j ? diag : 0.0);
    const double hw[3] = {0.5 * w[0], 0.5 * w[1], 0.5 * w[2]};
    add_skew(hw, A);
    /* the coupling block */
    double beta, bdot;
    if (t < s->prec3) {
        beta = 1.0 / 12.0 + t2 / 720.0;
        bdot = 1.0 / 360.0;
    } else {
        const double tinv = 1.0 / t, t2inv = tinv * tinv, inv = 1.0 / (2.0 * (1.0 - ct));
        beta = t2inv - st * tinv * inv;
        bdot = -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv;
    }
    const double wTp = dot3(w, p);
    double v3[3];
    for (int i = 0; i < 3; i++) v3[i] = (bdot * wTp) * w[i] - (t2 * bdot + 2.0 * beta) * p[i];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = v3[i] * w[j] + beta * w[i] * p[j] + (i == j ? wTp * beta : 0.0);
    const double hp[3] = {0.5 * p[0], 0.5 * p[1], 0.5 * p[2]};
    add_skew(hp, C);
    mm3(C, A, B);
    memset(L, 0, 36 * sizeof(double));
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            L[6 * i + j] = A[3 * i + j];
            L[6 * (i + 3) + j + 3] = A[3 * i + j];
            L[6 * i + j + 3] = B[3 * i + j];
        }
}

/* dq (n) = Jl^T (Jl Jl^T + damping I)^-1 e, Jl (6 x n row-major); Cholesky (SPD) */
static void dls_step(const Spec *s, const double *Jl, const double *e, double *dq)
{
    const int n = s->n;
    double A[36], x[6];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) {
            double acc = 0.0;
            for (int k = 0; k < n; k++) acc += Jl[i * n + k] * Jl[j * n + k];
            A[6 * i + j] = acc + (i == j ? s->damping : 0.0);
        }
    for (int j = 0; j < 6; j++) { /* A = L L^T in the lower triangle */
        double d = A[6 * j + j];
        for (int k = 0; k < j; k++) d -= A[6 * j + k] * A[6 * j + k];
        d = sqrt(d);
        A[6 * j + j] = d;
        for (int i = j + 1; i < 6; i++) {
            double v = A[6 * i + j];
            for (int k = 0; k < j; k++) v -= A[6 * i + k] * A[6 * j + k];
            A[6 * i + j] = v / d;
        }
    }
    for (int i = 0; i < 6; i++) {
        double v = e[i];
        for (int k = 0; k < i; k++) v -= A[6 * i + k] * x[k];
        x[i] = v / A[6 * i + i];
    }
    for (int i = 5; i >= 0; i--) {
        double v = x[i];
        for (int k = i + 1; k < 6; k++) v -= A[6 * k + i] * x[k];
        x[i] = v / A[6 * i + i];
    }
    for (int k = 0; k < n; k++) {
        double acc = 0.0;
        for (int i = 0; i < 6; i++) acc += Jl[i * n + k] * x[i];
        dq[k] = acc;
    }
}

/* One descent from q (n, clipped to the limits first) to the base-frame target T
 * (4 x 4 row-major); q is updated in place. Returns 1 if converged; *iters counts. */
static int descend_one(const Spec *s, const double *T, double *q, long *iters)
{
    const int n = s->n;
    const double *lo = s->lo, *hi = s->hi;
    const double Rt[9] = {T[0], T[1], T[2], T[4], T[5], T[6], T[8], T[9], T[10]};
    const double pt[3] = {T[3], T[7], T[11]};
    double R[9], p[3], J[6 * NMAX], Re[9], pe[3], e[6], L[36], Jl[6 * NMAX], dq[NMAX];
    double best = INFINITY;
    int best_it = 0;
    for (int k = 0; k < n; k++) q[k] = fmin(fmax(q[k], lo[k]), hi[k]);
    for (int it = 0; it < s->max_iters; it++) {
        (*iters)++;
        fk_jacobian(s, q, R, p, J);
        /* iMd = oMf^-1 target */
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                Re[3 * i + j] = R[i] * Rt[j] + R[3 + i] * Rt[3 + j] + R[6 + i] * Rt[6 + j];
        const double d[3] = {pt[0] - p[0], pt[1] - p[1], pt[2] - p[2]};
        mtv3(R, d, pe);
        log6(s, Re, pe, e);
        const double dp = sqrt(dot3(pe, pe)), dr = sqrt(dot3(e + 3, e + 3));
        if (dp <= s->pos_tol && dr <= s->rot_tol) return 1;
        const double nrm = dp + 0.1 * dr;
        if (nrm < s->stall_gain * best) {
            best = nrm;
            best_it = it;
        } else if (it - best_it >= s->stall_iters)
            break;
        /* Jl = Jlog6(iMd^-1) J */
        double Ri[9], pi[3];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) Ri[3 * i + j] = Re[3 * j + i];
        mv3(Ri, pe, pi);
        pi[0] = -pi[0], pi[1] = -pi[1], pi[2] = -pi[2];
        jlog6(s, Ri, pi, L);
        for (int i = 0; i < 6; i++)
            for (int k = 0; k < n; k++) {
                double acc = 0.0;
                for (int m = 0; m < 6; m++) acc += L[6 * i + m] * J[m * n + k];
                Jl[i * n + k] = acc;
            }
        dls_step(s, Jl, e, dq);
        /* a joint at a limit: drop those the step pushes outwards */
        int any_out = 0;
        for (int k = 0; k < n; k++)
            if ((q[k] <= lo[k] && dq[k] < 0) || (q[k] >= hi[k] && dq[k] > 0)) {
                any_out = 1;
                for (int i = 0; i < 6; i++) Jl[i * n + k] = 0.0;
            }
        if (any_out) dls_step(s, Jl, e, dq);
        double m = 0.0;
        for (int k = 0; k < n; k++) m = fmax(m, fabs(dq[k]));
        if (m > s->step_cap) {
            const double f = s->step_cap / m;
            for (int k = 0; k < n; k++) dq[k] *= f;
        }
        for (int k = 0; k < n; k++) q[k] = fmin(fmax(q[k] + dq[k], lo[k]), hi[k]);
    }
    return 0;
}

static PyObject *descend(PyObject *self, PyObject *args)
{
    Py_buffer chain, limits, targets, Q, ok;
    Spec s;
    if (!PyArg_ParseTuple(args, "y*iiy*y*w*w*iiddddd", &chain, &s.n, &s.last, &limits, &targets, &Q,
                          &ok, &s.max_iters, &s.stall_iters, &s.pos_tol, &s.rot_tol, &s.damping,
                          &s.stall_gain, &s.step_cap))
        return NULL;
    PyObject *res = NULL;
    const Py_ssize_t N = targets.len / (Py_ssize_t)(16 * sizeof(double));
    if (s.n < 1 || s.n > NMAX || s.last < 0 || s.last > s.n) {
        PyErr_Format(PyExc_ValueError, "descend: need 1 <= n <= %d joints and 0 <= last <= n", NMAX);
    } else if (chain.len != (Py_ssize_t)((15 * s.n + 12) * sizeof(double)) ||
               limits.len != (Py_ssize_t)(2 * s.n * sizeof(double)) ||
               targets.len != N * (Py_ssize_t)(16 * sizeof(double)) ||
               Q.len != N * s.n * (Py_ssize_t)sizeof(double) || ok.len != N) {
        PyErr_SetString(PyExc_ValueError, "descend: buffer sizes do not match n and the targets");
    } else {
        s.chain = chain.buf;
        s.lo = limits.buf;
        s.hi = s.lo + s.n;
        s.prec2 = pow(EPS, 1.0 / 3.0);
        s.prec3 = pow(EPS, 1.0 / 4.0);
        long iters = 0;
        const double *T = targets.buf;
        double *q = Q.buf;
        unsigned char *o = ok.buf;
        /* a batch lets other threads run; one target is too short to be worth the switch */
        PyThreadState *ts = N >= 16 ? PyEval_SaveThread() : NULL;
        for (Py_ssize_t i = 0; i < N; i++)
            o[i] = (unsigned char)descend_one(&s, T + 16 * i, q + s.n * i, &iters);
        if (ts) PyEval_RestoreThread(ts);
        res = PyLong_FromLong(iters);
    }
    PyBuffer_Release(&chain);
    PyBuffer_Release(&limits);
    PyBuffer_Release(&targets);
    PyBuffer_Release(&Q);
    PyBuffer_Release(&ok);
    return res;
}

static PyMethodDef methods[] = {
    {"descend", descend, METH_VARARGS, "Damped-least-squares IK descents of a revolute chain."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ik_dls", NULL, -1, methods};

PyMODINIT_FUNC PyInit__ik_dls(void) { return PyModule_Create(&module); }
