/* The batched collision check's sphere first pass (planner/world/batch_check.py), compiled.

   clear(ints, reals, lims, Q, finger, out): for each configuration Q[b] (B, n) [rad]
   with the fingers at `finger` [m], out[b] = 1 if every pair of the world's sphere model
   clears its limit (the configuration is proven free), 2 if an inner sphere of a link
   (inside its hull) is deeper in a box than its limit (proven colliding), else 0 (coal
   decides). Free where batch_check.py's numpy pass (`BatchChecker.clear_numpy`) says so,
   which tests/test_batch_check.py checks on random configurations.
   scan(ints, reals, lims, Q, finger, order, start) -> (p, hit): the first position
   p >= start of `order` whose configuration is not proven free (len(order) if none),
   and whether it is proven colliding.
   unproven(ints, reals, lims, q, finger, out) -> count: the level-1 entries (pairs) one
   configuration does not prove clear, so that coal checks only those (-1: proven
   colliding).

   The robot and world are data, packed by batch_check.py `_State.packed` into flat
   buffers (little-endian int64 and float64, C order), in this order:

   ints:  J nq n nf n_obj n_sph n_box n_pl  n1[3] n2[3]  n_in n3   (header: 16)
          parent[J] kind[J] (0 fixed, 1 revolute, 2 prismatic) iq[J]
          arm_iq[n] finger_iq[nf] o_joint[n_obj] s_joint[n_sph]
          per family k = sphere, box, plane:
            l1[n1, 2] (object a, other b), start[n1], count[n1], l2[n2, 2] (sphere a, other b)
          in_joint[n_in] hit[n3, 2] (inner sphere, box)
   reals: M0[J, 3, 4] axis[J, 3] finger_mult[nf] finger_offset[nf]
          o_c[n_obj, 3] s_c[n_sph, 3] (in their joints' frames)
          box_R[n_box, 3, 3] box_t[n_box, 3] box_h[n_box, 3] pl_n[n_pl, 3] pl_d[n_pl]
          in_c[n_in, 3] (inner spheres' centres in their joints' frames)
   lims:  per family: lim1[n1] lim2[n2] [m] (centre distances that prove clearance),
          then lim3[n3] [m] (a signed centre-box distance below it proves a collision)

   A level-1 entry compares two objects' bounding spheres (or one with a box / plane);
   where it fails, its level-2 entries (start, count) compare their spheres; any level-2
   failure makes the configuration unproven. Joint frames are computed as pinocchio's
   oMi: parent frame x placement x motion (Rodrigues about the axis, or a translation). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const int64_t *l1, *start, *count, *l2;
    const double *lim1, *lim2;
    int64_t n1, n2;
} Family;

/* C = A B for 3x4 rigid transforms (implicit last row 0 0 0 1). */
static inline void compose(const double *A, const double *B, double *C)
{
    for (int r = 0; r < 3; r++) {
        const double a0 = A[4 * r], a1 = A[4 * r + 1], a2 = A[4 * r + 2];
        for (int c = 0; c < 4; c++)
            C[4 * r + c] = a0 * B[c] + a1 * B[4 + c] + a2 * B[8 + c];
        C[4 * r + 3] += A[4 * r + 3];
    }
}

static inline void apply(const double *H, const double *p, double *o)
{
    for (int r = 0; r < 3; r++)
        o[r] = H[4 * r] * p[0] + H[4 * r + 1] * p[1] + H[4 * r + 2] * p[2] + H[4 * r + 3];
}

/* distance test of a point (a sphere's centre) against family k's other side (inlined:
   k is a constant at each call, `family`) */
static inline __attribute__((always_inline)) int pair_ok(int k, const double *pa, int64_t b, const double *cb_all, const double *box_R,
                   const double *box_t, const double *box_h, const double *pl_n,
                   const double *pl_d, double lim)
{
    if (k == 0) {
        const double *pb = cb_all + 3 * b;
        const double dx = pa[0] - pb[0], dy = pa[1] - pb[1], dz = pa[2] - pb[2];
        return dx * dx + dy * dy + dz * dz > lim * lim;
    }
    if (k == 1) {
        const double *R = box_R + 9 * b, *t = box_t + 3 * b, *h = box_h + 3 * b;
        const double x = pa[0] - t[0], y = pa[1] - t[1], z = pa[2] - t[2];
        double out = 0.0;
        for (int j = 0; j < 3; j++) {
            double u = fabs(x * R[j] + y * R[3 + j] + z * R[6 + j]) - h[j];
            if (u > 0.0)
                out += u * u;
        }
        return out > lim * lim;
    }
    const double *nv = pl_n + 3 * b;
    return pa[0] * nv[0] + pa[1] * nv[1] + pa[2] * nv[2] - pl_d[b] > lim;
}

typedef struct {
    int64_t J, nq, n, nf, n_obj, n_sph, n3;
    const int64_t *parent, *kind, *iq, *arm_iq, *fin_iq, *o_joint, *s_joint, *in_joint, *hit;
    const double *M0, *axis, *fmult, *foff, *o_c, *s_c, *box_R, *box_t, *box_h, *pl_n, *pl_d;
    const double *in_c, *lim3;
    Family fam[3];
    double *H, *oc, *sc, *x; /* work: frames (J, 3, 4), centres, the full configuration */
} Pass;

/* Unpack the buffers (their layout: the header comment); 0 and an exception if their
   sizes disagree with the header or memory runs out. */
static int unpack(Pass *P, const Py_buffer *bi, const Py_buffer *br, const Py_buffer *bl)
{
    const int64_t *I = bi->buf;
    const double *R = br->buf, *L = bl->buf;
    P->H = NULL;
    if (bi->len < 16 * 8) {
        PyErr_SetString(PyExc_ValueError, "sphere pass: packed ints too short");
        return 0;
    }
    const int64_t J = I[0], nq = I[1], n = I[2], nf = I[3], n_obj = I[4], n_sph = I[5];
    const int64_t n_box = I[6], n_pl = I[7];
    const int64_t *n1 = I + 8, *n2 = I + 11, n_in = I[14], n3 = I[15];
    int64_t ni = 16 + 3 * J + n + nf + n_obj + n_sph + n_in + 2 * n3;
    int64_t nr = 12 * J + 3 * J + 2 * nf + 3 * n_obj + 3 * n_sph + 15 * n_box + 4 * n_pl;
    int64_t nl = n3;
    nr += 3 * n_in;
    for (int k = 0; k < 3; k++) {
        ni += 4 * n1[k] + 2 * n2[k];
        nl += n1[k] + n2[k];
    }
    if (n <= 0 || bi->len != ni * 8 || br->len != nr * 8 || bl->len != nl * 8) {
        PyErr_SetString(PyExc_ValueError, "sphere pass: buffer sizes do not match the header");
        return 0;
    }
    P->J = J, P->nq = nq, P->n = n, P->nf = nf, P->n_obj = n_obj, P->n_sph = n_sph;
    P->n3 = n3;
    P->parent = I + 16, P->kind = P->parent + J, P->iq = P->kind + J, P->arm_iq = P->iq + J;
    P->fin_iq = P->arm_iq + n, P->o_joint = P->fin_iq + nf, P->s_joint = P->o_joint + n_obj;
    const int64_t *p = P->s_joint + n_sph;
    P->M0 = R, P->axis = R + 12 * J, P->fmult = P->axis + 3 * J, P->foff = P->fmult + nf;
    P->o_c = P->foff + nf, P->s_c = P->o_c + 3 * n_obj, P->box_R = P->s_c + 3 * n_sph;
    P->box_t = P->box_R + 9 * n_box, P->box_h = P->box_t + 3 * n_box;
    P->pl_n = P->box_h + 3 * n_box, P->pl_d = P->pl_n + 3 * n_pl;
    const double *lp = L;
    for (int k = 0; k < 3; k++) {
        Family *f = P->fam + k;
        f->n1 = n1[k], f->n2 = n2[k];
        f->l1 = p, f->start = p + 2 * n1[k], f->count = f->start + n1[k];
        f->l2 = f->count + n1[k];
        p = f->l2 + 2 * n2[k];
        f->lim1 = lp, f->lim2 = lp + n1[k];
        lp += n1[k] + n2[k];
    }
    P->in_joint = p, P->hit = p + n_in, P->in_c = P->pl_d + n_pl, P->lim3 = lp;
    P->H = malloc(sizeof(double) * (12 * J + 3 * n_obj + 3 * n_sph + nq + 1));
    if (!P->H) {
        PyErr_NoMemory();
        return 0;
    }
    P->oc = P->H + 12 * J, P->sc = P->oc + 3 * n_obj, P->x = P->sc + 3 * n_sph;
    return 1;
}

/* 1 if an inner sphere (its centre at frames H) is deeper in its box than its limit. */
static int collides(const Pass *P)
{
    for (int64_t e = 0; e < P->n3; e++) {
        const int64_t t = P->hit[2 * e], b = P->hit[2 * e + 1];
        double c[3];
        apply(P->H + 12 * P->in_joint[t], P->in_c + 3 * t, c);
        const double *R = P->box_R + 9 * b, *bt = P->box_t + 3 * b, *h = P->box_h + 3 * b;
        const double x = c[0] - bt[0], y = c[1] - bt[1], z = c[2] - bt[2];
        double out = 0.0, in = -INFINITY;
        for (int j = 0; j < 3; j++) { /* signed distance of the centre to the box */
            const double u = fabs(x * R[j] + y * R[3 + j] + z * R[6 + j]) - h[j];
            if (u > 0.0)
                out += u * u;
            if (u > in)
                in = u;
        }
        const double sd = out > 0.0 ? sqrt(out) : in;
        if (sd < P->lim3[e])
            return 1;
    }
    return 0;
}

/* 0 if a level-2 entry of family k fails (its level-1 entry failed first), else 1;
   *spheres: whether the spheres' centres are computed yet (once per configuration). */
static inline __attribute__((always_inline)) int family(const Pass *P, int k, int *spheres)
{
    const Family *f = P->fam + k;
    const double *oc = P->oc;
    double *sc = P->sc;
    for (int64_t e = 0; e < f->n1; e++) {
        const int64_t a = f->l1[2 * e], o = f->l1[2 * e + 1];
        if (pair_ok(k, oc + 3 * a, o, oc, P->box_R, P->box_t, P->box_h, P->pl_n, P->pl_d,
                    f->lim1[e]))
            continue;
        if (!*spheres) { /* the spheres' centres, once level 1 fails somewhere */
            for (int64_t s = 0; s < P->n_sph; s++)
                apply(P->H + 12 * P->s_joint[s], P->s_c + 3 * s, sc + 3 * s);
            *spheres = 1;
        }
        const int64_t e0 = f->start[e], e1 = e0 + f->count[e];
        for (int64_t e2 = e0; e2 < e1; e2++)
            if (!pair_ok(k, sc + 3 * f->l2[2 * e2], f->l2[2 * e2 + 1], sc, P->box_R, P->box_t,
                         P->box_h, P->pl_n, P->pl_d, f->lim2[e2]))
                return 0;
    }
    return 1;
}

/* The joint frames H and the objects' bounding-sphere centres at configuration q. */
static inline __attribute__((always_inline)) void frames(const Pass *P, const double *q,
                                                         double finger)
{
    double *H = P->H, *x = P->x, *oc = P->oc;
    for (int64_t i = 0; i < P->nq; i++)
        x[i] = 0.0;
    for (int64_t i = 0; i < P->n; i++)
        x[P->arm_iq[i]] = q[i];
    for (int64_t i = 0; i < P->nf; i++)
        x[P->fin_iq[i]] = P->fmult[i] * finger + P->foff[i];
    memset(H, 0, sizeof(double) * 12);
    H[0] = H[5] = H[10] = 1.0;
    for (int64_t j = 1; j < P->J; j++) {
        double A[12], Mq[12];
        const int64_t kind = P->kind[j];
        compose(H + 12 * P->parent[j], P->M0 + 12 * j, A);
        const double v = kind ? x[P->iq[j]] : 0.0, *a = P->axis + 3 * j;
        if (kind == 1 && a[0] == 0.0 && a[1] == 0.0 && a[2] == 1.0) { /* about z */
            const double s = sin(v), c = cos(v);
            double *O = H + 12 * j;
            for (int r = 0; r < 3; r++) {
                const double x0 = A[4 * r], x1 = A[4 * r + 1];
                O[4 * r] = x0 * c + x1 * s;
                O[4 * r + 1] = x1 * c - x0 * s;
                O[4 * r + 2] = A[4 * r + 2];
                O[4 * r + 3] = A[4 * r + 3];
            }
        } else if (kind == 1) { /* Rodrigues: I + s K + (1 - c) K^2 */
            const double s = sin(v), c = cos(v), t = 1.0 - c;
            memset(Mq, 0, sizeof Mq);
            Mq[0] = c + t * a[0] * a[0];
            Mq[1] = t * a[0] * a[1] - s * a[2];
            Mq[2] = t * a[0] * a[2] + s * a[1];
            Mq[4] = t * a[0] * a[1] + s * a[2];
            Mq[5] = c + t * a[1] * a[1];
            Mq[6] = t * a[1] * a[2] - s * a[0];
            Mq[8] = t * a[0] * a[2] - s * a[1];
            Mq[9] = t * a[1] * a[2] + s * a[0];
            Mq[10] = c + t * a[2] * a[2];
            compose(A, Mq, H + 12 * j);
        } else {
            memcpy(H + 12 * j, A, sizeof A);
            if (kind == 2)
                for (int r = 0; r < 3; r++)
                    H[12 * j + 4 * r + 3] +=
                        (A[4 * r] * a[0] + A[4 * r + 1] * a[1] + A[4 * r + 2] * a[2]) * v;
        }
    }
    for (int64_t o = 0; o < P->n_obj; o++)
        apply(H + 12 * P->o_joint[o], P->o_c + 3 * o, oc + 3 * o);
}

/* 1 if the sphere model proves configuration q (n,) [rad] free, fingers at `finger`;
   2 if it proves it colliding (`collides`); else 0. */
static int proven(const Pass *P, const double *q, double finger)
{
    frames(P, q, finger);
    int spheres = 0;
    if (!family(P, 0, &spheres) || !family(P, 1, &spheres) || !family(P, 2, &spheres))
        return collides(P) ? 2 : 0;
    return 1;
}

/* The level-1 entries of family k (numbered from `off`) that have a failing level-2
   entry, appended to out at *cnt: the pairs the model does not prove clear. */
static void family_list(const Pass *P, int k, int *spheres, int64_t off, int64_t *out,
                        int64_t *cnt)
{
    const Family *f = P->fam + k;
    double *sc = P->sc;
    for (int64_t e = 0; e < f->n1; e++) {
        const int64_t a = f->l1[2 * e], o = f->l1[2 * e + 1];
        if (pair_ok(k, P->oc + 3 * a, o, P->oc, P->box_R, P->box_t, P->box_h, P->pl_n,
                    P->pl_d, f->lim1[e]))
            continue;
        if (!*spheres) {
            for (int64_t s = 0; s < P->n_sph; s++)
                apply(P->H + 12 * P->s_joint[s], P->s_c + 3 * s, sc + 3 * s);
            *spheres = 1;
        }
        const int64_t e0 = f->start[e], e1 = e0 + f->count[e];
        for (int64_t e2 = e0; e2 < e1; e2++)
            if (!pair_ok(k, sc + 3 * f->l2[2 * e2], f->l2[2 * e2 + 1], sc, P->box_R, P->box_t,
                         P->box_h, P->pl_n, P->pl_d, f->lim2[e2])) {
                out[(*cnt)++] = off + e;
                break;
            }
    }
}

/* unproven(ints, reals, lims, q, finger, out) -> count: for one configuration q (n,),
   the level-1 entries (families in order, numbered on) it does not prove clear, written
   to out (int64, at least n1 total); -1 if it proves q colliding (as `proven`'s 2). */
static PyObject *unproven(PyObject *self, PyObject *args)
{
    Py_buffer bi, br, bl, bq, bo;
    double finger;
    if (!PyArg_ParseTuple(args, "y*y*y*y*dw*", &bi, &br, &bl, &bq, &finger, &bo))
        return NULL;
    PyObject *ret = NULL;
    Pass P;
    if (unpack(&P, &bi, &br, &bl)) {
        const int64_t n1 = P.fam[0].n1 + P.fam[1].n1 + P.fam[2].n1;
        if (bq.len != P.n * 8 || bo.len < n1 * 8) {
            PyErr_SetString(PyExc_ValueError, "sphere pass: q (n,) float64, out (n1,) int64");
        } else {
            int64_t cnt = 0, off = 0;
            int spheres = 0;
            frames(&P, (const double *)bq.buf, finger);
            for (int k = 0; k < 3; k++) {
                family_list(&P, k, &spheres, off, (int64_t *)bo.buf, &cnt);
                off += P.fam[k].n1;
            }
            ret = PyLong_FromLongLong(cnt && collides(&P) ? -1 : (long long)cnt);
        }
    }
    free(P.H);
    PyBuffer_Release(&bi);
    PyBuffer_Release(&br);
    PyBuffer_Release(&bl);
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bo);
    return ret;
}

static PyObject *clear(PyObject *self, PyObject *args)
{
    Py_buffer bi, br, bl, bq, bo;
    double finger;
    if (!PyArg_ParseTuple(args, "y*y*y*y*dw*", &bi, &br, &bl, &bq, &finger, &bo))
        return NULL;
    PyObject *ret = NULL;
    Pass P;
    if (unpack(&P, &bi, &br, &bl)) {
        const Py_ssize_t B = bq.len / (Py_ssize_t)(8 * P.n);
        if (bq.len != B * P.n * 8 || bo.len != B) {
            PyErr_SetString(PyExc_ValueError, "sphere pass: Q (B, n) float64, out (B,) uint8");
        } else {
            uint8_t *out = bo.buf;
            for (Py_ssize_t b = 0; b < B; b++)
                out[b] = (uint8_t)proven(&P, (const double *)bq.buf + b * P.n, finger);
            ret = Py_None;
            Py_INCREF(ret);
        }
    }
    free(P.H);
    PyBuffer_Release(&bi);
    PyBuffer_Release(&br);
    PyBuffer_Release(&bl);
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bo);
    return ret;
}

/* scan(ints, reals, lims, Q, finger, order, start) -> (p, hit): the first position
   p >= start of order (int64 indices into Q's rows) whose configuration the pass does
   not prove free, or len(order), and 1 if it proves that one colliding: lazily, so that
   coal can check that one before the rest. */
static PyObject *scan(PyObject *self, PyObject *args)
{
    Py_buffer bi, br, bl, bq, bo;
    double finger;
    Py_ssize_t start;
    if (!PyArg_ParseTuple(args, "y*y*y*y*dy*n", &bi, &br, &bl, &bq, &finger, &bo, &start))
        return NULL;
    PyObject *ret = NULL;
    Pass P;
    if (unpack(&P, &bi, &br, &bl)) {
        const Py_ssize_t B = bq.len / (Py_ssize_t)(8 * P.n), m = bo.len / 8;
        const int64_t *order = bo.buf;
        Py_ssize_t p = start < 0 ? 0 : start;
        int bad = bq.len != B * P.n * 8 || bo.len != m * 8;
        for (Py_ssize_t i = 0; i < m && !bad; i++)
            bad = order[i] < 0 || order[i] >= B;
        if (bad) {
            PyErr_SetString(PyExc_ValueError, "sphere pass: Q (B, n) float64, order int64 < B");
        } else {
            int code = 1;
            while (p < m && (code = proven(&P, (const double *)bq.buf + order[p] * P.n,
                                           finger)) == 1)
                p++;
            ret = Py_BuildValue("(ni)", p < m ? p : m, p < m && code == 2);
        }
    }
    free(P.H);
    PyBuffer_Release(&bi);
    PyBuffer_Release(&br);
    PyBuffer_Release(&bl);
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bo);
    return ret;
}

static PyMethodDef methods[] = {
    {"clear", clear, METH_VARARGS,
     "clear(ints, reals, lims, Q, finger, out): the sphere first pass (see the source)."},
    {"scan", scan, METH_VARARGS,
     "scan(ints, reals, lims, Q, finger, order, start) -> (first unproven position, hit)."},
    {"unproven", unproven, METH_VARARGS,
     "unproven(ints, reals, lims, q, finger, out) -> count of pairs not proven clear."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_sphere_pass", "The batched collision check's sphere pass.", -1,
    methods,
};

PyMODINIT_FUNC PyInit__sphere_pass(void) { return PyModule_Create(&module); }
