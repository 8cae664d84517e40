/* The lowest point of a hand's pieces along per-pose directions, compiled: the kernel of
 * graspdb/grippers/lowest.py (`LowestOfAll`), the same answers as its numpy passes.
 *
 * One kernel: for each pose, over S point sets each with its own row (a direction d and
 * an offset t: the plane's normal and height in the set's frame), the minimum of
 * d . v + t over the sets' points, evaluating only
 *   - the set whose box's lowest corner is lowest, then each other set whose box's lowest
 *     corner (less `slack`) is below the minimum so far;
 *   - in a set, the candidates of d's cube-map cell (lowest.py's tables: every point that
 *     is the lowest for some direction of the cell).
 * The values are the same products and sums as numpy's (x dx + y dy) + z dz, in that
 * order (built with -ffp-contract=off: no fused multiply-adds), so the minimum is the
 * same bits. No gripper is named here: the sets come in as arrays.
 *
 * Why C: numpy needs about fifty passes over the rows for this (cells, gathers, CSR
 * expansion, reductions); a hand check asks for a few thousand poses at a time.
 *
 * The rows: set 0's is given per pose (z: a row of the pose, e.g. its z row for the
 * table); set s >= 1 sits at a frame T_s in set 0's frame (per pose), its row z T_s,
 * computed here as numpy does, z0 T[0] + z1 T[1] + z2 T[2] + z3 T[3] row by row.
 *
 * Python signature (float64 / int64 C-contiguous buffers; z and frames finite):
 *   lowest(z, frames, xyz, box, start, cand, cells, slack, out) -> None
 *   z      : n * 4 doubles, set 0's row per pose: d (3), t
 *   frames : n * (S - 1) * 16 doubles, per pose the sets' frames (4 x 4, row-major)
 *   xyz   : K * 3 doubles, every set's points, set after set
 *   box   : S * 6 doubles, each set's box: centre (3), half extents (3)
 *   start : S * 6 cells^2 + 1 int64, CSR offsets into cand, set by set, cell by cell
 *           (cells in lowest.py's `_cells` order)
 *   cand  : int64 indices into the points
 *   cells : the cube map's cells per face edge
 *   slack : [m] taken off the boxes' bounds (their rounding)
 *   out   : n doubles
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static long cell_of(const double *d, long G)
{
    double ax = fabs(d[0]), ay = fabs(d[1]), az = fabs(d[2]);
    int is_x = ax >= ay && ax >= az;
    int is_y = !is_x && ay >= az;
    int f = is_x ? 0 : (is_y ? 1 : 2);
    double top = d[f], u = d[(f + 1) % 3], v = d[(f + 2) % 3];
    long out = (2 * f + (top >= 0.0)) * G;
    double scale = fabs(top);
    if (!(scale > 0.0))
        scale = 1.0;
    double xs[2] = {u, v};
    for (int i = 0; i < 2; i++) {
        double b = floor((xs[i] / scale + 1.0) * ((double)G / 2.0));
        if (isnan(b))
            b = 0.0;
        long k = b < 0.0 ? 0 : (b > (double)(G - 1) ? G - 1 : (long)b);
        out = i == 0 ? out + k : out * G + k;
    }
    return out;
}

static double set_min(const double *r, long s, const double *xyz, const long long *start,
                      const long long *cand, long G)
{
    long cell = s * 6 * G * G + cell_of(r, G);
    double m = INFINITY;
    for (long long c = start[cell]; c < start[cell + 1]; c++) {
        const double *p = xyz + 3 * cand[c];
        double val = p[0] * r[0] + p[1] * r[1] + p[2] * r[2];
        if (val < m)
            m = val;
    }
    return m + r[3];
}

static PyObject *lowest(PyObject *self, PyObject *args)
{
    Py_buffer zrow, frames, xyz, box, start, cand, out;
    long G;
    double slack;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*ldw*", &zrow, &frames, &xyz, &box, &start, &cand,
                          &G, &slack, &out))
        return NULL;
    long n = (long)(out.len / sizeof(double));
    long S = (long)(box.len / (6 * sizeof(double)));
    PyObject *ret = NULL;
    if (S < 1 || S > 64 || G < 1 || zrow.len != (Py_ssize_t)(n * 4 * sizeof(double)) ||
        frames.len != (Py_ssize_t)(n * (S - 1) * 16 * sizeof(double)) ||
        start.len != (Py_ssize_t)((S * 6 * G * G + 1) * sizeof(long long))) {
        PyErr_SetString(PyExc_ValueError, "lowest: inconsistent buffer sizes");
        goto done;
    }
    const double *Z = zrow.buf, *F = frames.buf, *P = xyz.buf, *B = box.buf;
    const long long *st = start.buf, *cd = cand.buf;
    double *z = out.buf, lb[64], rk[4 * 64];
    Py_BEGIN_ALLOW_THREADS
    for (long k = 0; k < n; k++) {
        const double *zk = Z + 4 * k;
        for (int j = 0; j < 4; j++)
            rk[j] = zk[j];
        for (long s = 1; s < S; s++) {
            const double *T = F + 16 * ((S - 1) * k + s - 1);
            for (int j = 0; j < 4; j++)
                rk[4 * s + j] = zk[0] * T[j] + zk[1] * T[4 + j] + zk[2] * T[8 + j] + zk[3] * T[12 + j];
        }
        long first = 0;
        for (long s = 0; s < S; s++) {
            const double *r = rk + 4 * s, *b = B + 6 * s;
            lb[s] = r[0] * b[0] + r[1] * b[1] + r[2] * b[2] -
                    (fabs(r[0]) * b[3] + fabs(r[1]) * b[4] + fabs(r[2]) * b[5]) + r[3] - slack;
            if (lb[s] < lb[first])
                first = s;
        }
        double m = set_min(rk + 4 * first, first, P, st, cd, G);
        for (long s = 0; s < S; s++) {
            if (s != first && lb[s] < m) {
                double v = set_min(rk + 4 * s, s, P, st, cd, G);
                if (v < m)
                    m = v;
            }
        }
        z[k] = m;
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&zrow);
    PyBuffer_Release(&frames);
    PyBuffer_Release(&xyz);
    PyBuffer_Release(&box);
    PyBuffer_Release(&start);
    PyBuffer_Release(&cand);
    PyBuffer_Release(&out);
    return ret;
}

static PyMethodDef methods[] = {
    {"lowest", lowest, METH_VARARGS, "The lowest of point sets along per-pose rows and frames (lowest.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lowest", NULL, -1, methods};

PyMODINIT_FUNC PyInit__lowest(void) { return PyModule_Create(&module); }
