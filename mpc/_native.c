/* mpc._native: the numeric kernels of the MPC cycle in C.
 *
 * Each function is one Python call where numpy took dozens of small ones:
 *
 *   reference(p0, yaw0, cmd, n, dt, height, shoulders, v_shift_gain) -> (x_ref, shoulders)
 *       (mpc.references.reference_unchecked: the constant-twist reference of the horizon)
 *   footholds(base, yaw, v, wz, cmd, shoulders, t_stance, t_remaining, height, k,
 *             max_offset, g) -> (..., 4, 2)   (mpc.heuristic.footholds_unchecked)
 *   swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs, tau)
 *   swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t)
 *       -> (pos, vel, acc)   (mpc.swing.SwingTrajectory: its fit and the references of a
 *       whole MPC node)
 *
 * Why C: numpy spent most of these functions' time in per-call overheads on 3- to
 * 36-element arrays (references, footholds and swing ~200 us a cycle; docs/results.md,
 * "Env throughput per core"); each kernel takes 0.3-2 us. Each Python caller keeps its
 * signature and argument checks. The results equal the numpy formulas they replaced
 * (tests of the references, heuristic and swing) to rounding. The kernels do not check
 * finiteness (the callers do, except swing_fit, which names a non-finite input itself).
 * The robot's kernels of the 1 kHz tick (kinematics, leg torques, simulator state) are in
 * envs/_native.c; the argument parsing both use is in native_common.h.
 */
#include "native_common.h"

/* --------------------------------------------------------------------- argument parsing */
/* A C-contiguous float64 view of a planar point or vector given with 2 or 3 values (new
 * reference; the xy are used). */
static PyArrayObject *as_xy(PyObject *obj, const char *name) {
    PyArrayObject *a = (PyArrayObject *)PyArray_FROM_OTF(obj, NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (a != NULL && PyArray_SIZE(a) != 2 && PyArray_SIZE(a) != 3) {
        PyErr_Format(PyExc_ValueError, "%s must have 2 or 3 values, got %zd", name, (Py_ssize_t)PyArray_SIZE(a));
        Py_DECREF(a);
        return NULL;
    }
    return a;
}

/* ------------------------------------------------------------- command references, footholds */
/* xy displacement after t of a constant twist (v in the frame that starts at yaw0):
 * the exact arc  t sin(h)/h R(yaw0 + h) v,  h = wz t / 2 (a straight line when wz t = 0) */
static void arc(double yaw0, double vx, double vy, double wz, double t, double *out) {
    double half = 0.5 * wz * t, scale = half != 0.0 ? t * sin(half) / half : t;
    double c = cos(yaw0 + half), s = sin(yaw0 + half);
    out[0] = scale * (c * vx - s * vy);
    out[1] = scale * (s * vx + c * vy);
}

static PyObject *reference(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    /* reference(p0 (2|3,), yaw0, cmd (3,), n, dt, height, shoulders (4, 2), v_shift_gain) */
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "reference() takes 8 arguments (%zd given)", nargs);
        return NULL;
    }
    double yaw0 = PyFloat_AsDouble(args[1]), dt = PyFloat_AsDouble(args[4]);
    double height = PyFloat_AsDouble(args[5]), gain = PyFloat_AsDouble(args[7]);
    Py_ssize_t n = PyLong_AsSsize_t(args[3]);
    if (PyErr_Occurred()) return NULL;
    if (n < 1) {
        PyErr_Format(PyExc_ValueError, "n must be >= 1, got %zd", n);
        return NULL;
    }
    PyArrayObject *p0_arr = as_xy(args[0], "p0");
    if (p0_arr == NULL) return NULL;
    static const char *const names[] = {"cmd", "shoulders"};
    static const npy_intp sizes[] = {3, 8};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE};
    PyObject *objs[2] = {args[2], args[6]};
    PyArrayObject *in[2];
    if (parse_arrays(objs, in, types, sizes, names, 2) < 0) {
        Py_DECREF(p0_arr);
        return NULL;
    }
    const double *p0 = DATA(p0_arr), *cmd = DATA(in[0]), *sh = DATA(in[1]);
    npy_intp dx[2] = {n + 1, 12}, ds[3] = {n + 1, 4, 2};
    PyArrayObject *x_ref_arr = (PyArrayObject *)PyArray_ZEROS(2, dx, NPY_DOUBLE, 0);
    PyArrayObject *sh_arr = (PyArrayObject *)PyArray_SimpleNew(3, ds, NPY_DOUBLE);
    if (x_ref_arr == NULL || sh_arr == NULL) {
        Py_XDECREF(x_ref_arr);
        Py_XDECREF(sh_arr);
        Py_DECREF(p0_arr);
        release(in, 2);
        return NULL;
    }
    double *x_ref = PyArray_DATA(x_ref_arr), *shoulders = PyArray_DATA(sh_arr);
    double vx = cmd[0], vy = cmd[1], wz = cmd[2];
    for (Py_ssize_t k = 0; k <= n; k++) {
        double t = (double)k * dt, yaw = yaw0 + wz * t, d[2];
        arc(yaw0, vx, vy, wz, t, d);
        double c = cos(yaw), s = sin(yaw), *row = x_ref + 12 * k;
        row[0] = p0[0] + d[0];
        row[1] = p0[1] + d[1];
        row[2] = height;
        row[5] = yaw;
        row[6] = c * vx - s * vy;
        row[7] = s * vx + c * vy;
        row[11] = wz;
        for (int i = 0; i < 4; i++) {
            const double *b = sh + 2 * i;
            double *o = shoulders + 8 * k + 2 * i;
            o[0] = row[0] + (c * b[0] - s * b[1]) + gain * row[6];
            o[1] = row[1] + (s * b[0] + c * b[1]) + gain * row[7];
        }
    }
    Py_DECREF(p0_arr);
    release(in, 2);
    return Py_BuildValue("(NN)", x_ref_arr, sh_arr);
}

static PyObject *footholds(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    /* footholds(base (2|3,), yaw, v (2|3,), wz, cmd (3,), shoulders (4, 2), t_stance (4,),
     *           t_remaining (..., 4), height, k, max_offset, g) -> (..., 4, 2) */
    if (nargs != 12) {
        PyErr_Format(PyExc_TypeError, "footholds() takes 12 arguments (%zd given)", nargs);
        return NULL;
    }
    double yaw = PyFloat_AsDouble(args[1]), wz = PyFloat_AsDouble(args[3]);
    double height = PyFloat_AsDouble(args[8]), gain = PyFloat_AsDouble(args[9]);
    double max_offset = PyFloat_AsDouble(args[10]), g = PyFloat_AsDouble(args[11]);
    if (PyErr_Occurred()) return NULL;
    PyArrayObject *vecs[2] = {as_xy(args[0], "base"), NULL};
    if (vecs[0] == NULL) return NULL;
    vecs[1] = as_xy(args[2], "v");
    if (vecs[1] == NULL) {
        Py_DECREF(vecs[0]);
        return NULL;
    }
    PyArrayObject *tr_arr = (PyArrayObject *)PyArray_FROM_OTF(args[7], NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (tr_arr == NULL || PyArray_NDIM(tr_arr) < 1 || PyArray_DIM(tr_arr, PyArray_NDIM(tr_arr) - 1) != 4) {
        if (tr_arr != NULL) PyErr_SetString(PyExc_ValueError, "t_remaining must have shape (..., 4)");
        Py_XDECREF(tr_arr);
        Py_DECREF(vecs[0]);
        Py_DECREF(vecs[1]);
        return NULL;
    }
    static const char *const names[] = {"cmd", "shoulders", "t_stance"};
    static const npy_intp sizes[] = {3, 8, 4};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE};
    PyObject *objs[3] = {args[4], args[5], args[6]};
    PyArrayObject *in[3];
    if (parse_arrays(objs, in, types, sizes, names, 3) < 0) {
        Py_DECREF(tr_arr);
        Py_DECREF(vecs[0]);
        Py_DECREF(vecs[1]);
        return NULL;
    }
    int nd = PyArray_NDIM(tr_arr);
    npy_intp shape[NPY_MAXDIMS];
    for (int i = 0; i < nd; i++) shape[i] = PyArray_DIM(tr_arr, i);
    shape[nd] = 2;
    PyArrayObject *out_arr = (PyArrayObject *)PyArray_SimpleNew(nd + 1, shape, NPY_DOUBLE);
    if (out_arr == NULL) {
        release(in, 3);
        Py_DECREF(tr_arr);
        Py_DECREF(vecs[0]);
        Py_DECREF(vecs[1]);
        return NULL;
    }
    const double *base = DATA(vecs[0]), *v = DATA(vecs[1]), *cmd = DATA(in[0]), *sh = DATA(in[1]);
    const double *ts = DATA(in[2]), *tr = DATA(tr_arr);
    double *out = PyArray_DATA(out_arr);
    /* the measured velocity in the horizontal frame, and the touchdown offsets from the shoulders */
    double cy = cos(-yaw), sy = sin(-yaw);
    double vh[2] = {cy * v[0] - sy * v[1], sy * v[0] + cy * v[1]};
    double w_cmd = cmd[2], cross[2] = {vh[1] * w_cmd, -vh[0] * w_cmd}, capture = 0.5 * sqrt(height / g);
    double local[8];
    for (int i = 0; i < 4; i++)
        for (int a = 0; a < 2; a++) {
            double o = (0.5 * ts[i]) * vh[a] + gain * (vh[a] - cmd[a]) + capture * cross[a];
            o = o > max_offset ? max_offset : (o < -max_offset ? -max_offset : o);   /* a NaN passes */
            local[2 * i + a] = sh[2 * i + a] + o;
        }
    /* carried along the base's arc over the remaining swing, then into the world */
    double cw = cos(yaw), sw = sin(yaw);
    npy_intp m = PyArray_SIZE(tr_arr);
    for (npy_intp e = 0; e < m; e++) {
        int i = (int)(e % 4);
        double t = tr[e], d[2], c = cos(wz * t), s = sin(wz * t);
        arc(0.0, vh[0], vh[1], wz, t, d);
        double lx = d[0] + (c * local[2 * i] - s * local[2 * i + 1]);
        double ly = d[1] + (s * local[2 * i] + c * local[2 * i + 1]);
        out[2 * e] = base[0] + (cw * lx - sw * ly);
        out[2 * e + 1] = base[1] + (sw * lx + cw * ly);
    }
    release(in, 3);
    Py_DECREF(tr_arr);
    Py_DECREF(vecs[0]);
    Py_DECREF(vecs[1]);
    return (PyObject *)out_arr;
}

/* ---------------------------------------------------------------------- swing references */
/* swing_fit(t_elapsed (4,), t_total (4,), pos0, vel0, acc0, target (4, 2), min_remaining)
 *   -> (coeffs (4, 6, 2), tau (4,)): per foot the quintic x(s) = sum_j c_j s^j from the
 * current position, velocity and acceleration to the target with zero final velocity and
 * acceleration over the remaining tau = T - t; below min_remaining the foot is put on the
 * target (c_0 = target, tau = 0), which keeps 1/tau^5 out. A non-finite input raises
 * ValueError naming it. */
static PyObject *swing_fit(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"t_elapsed", "t_total", "pos0", "vel0", "acc0", "target"};
    static const npy_intp sizes[] = {4, 4, 8, 8, 8, 8};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE};
    PyArrayObject *in[6];
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "swing_fit() takes 7 arguments (%zd given)", nargs);
        return NULL;
    }
    double min_remaining = PyFloat_AsDouble(args[6]);
    if (PyErr_Occurred()) return NULL;
    if (parse_arrays(args, in, types, sizes, names, 6) < 0) return NULL;
    for (int i = 0; i < 6; i++) {
        const double *x = DATA(in[i]);
        for (npy_intp k = 0; k < sizes[i]; k++)
            if (!isfinite(x[k])) {
                PyErr_Format(PyExc_ValueError, "%s must be finite", names[i]);
                release(in, 6);
                return NULL;
            }
    }
    const double *te = DATA(in[0]), *T = DATA(in[1]), *p0 = DATA(in[2]), *v0 = DATA(in[3]);
    const double *a0 = DATA(in[4]), *pf = DATA(in[5]);
    npy_intp dc[3] = {4, 6, 2}, dt[1] = {4};
    PyArrayObject *c_arr = (PyArrayObject *)PyArray_ZEROS(3, dc, NPY_DOUBLE, 0);
    PyArrayObject *tau_arr = (PyArrayObject *)PyArray_SimpleNew(1, dt, NPY_DOUBLE);
    if (c_arr == NULL || tau_arr == NULL) {
        Py_XDECREF(c_arr);
        Py_XDECREF(tau_arr);
        release(in, 6);
        return NULL;
    }
    double *coeffs = PyArray_DATA(c_arr), *tau_out = PyArray_DATA(tau_arr);
    for (int f = 0; f < 4; f++) {
        double tau = T[f] - te[f], *c = coeffs + 12 * f;
        tau = tau > 0.0 ? tau : 0.0;
        if (tau < min_remaining) {
            c[0] = pf[2 * f];
            c[1] = pf[2 * f + 1];
            tau_out[f] = 0.0;
            continue;
        }
        double t2 = tau * tau, t3 = t2 * tau;
        for (int a = 0; a < 2; a++) {
            int e = 2 * f + a;
            /* [c3 c4 c5] tau^(3,4,5) = K [d, v0 tau, a0 tau^2], K = [[10,-6,-1.5],[-15,8,1.5],[6,-3,-0.5]] */
            double d = pf[e] - p0[e], v = v0[e] * tau, acc = a0[e] * t2;
            c[a] = p0[e];
            c[2 + a] = v0[e];
            c[4 + a] = 0.5 * a0[e];
            c[6 + a] = (10.0 * d - 6.0 * v - 1.5 * acc) / t3;
            c[8 + a] = (-15.0 * d + 8.0 * v + 1.5 * acc) / (t3 * tau);
            c[10 + a] = (6.0 * d - 3.0 * v - 0.5 * acc) / (t3 * t2);
        }
        tau_out[f] = tau;
    }
    release(in, 6);
    return Py_BuildValue("(NN)", c_arr, tau_arr);
}

/* swing_evaluate(coeffs (4, 6, 2), t0, tau, t_total, z_ground, planned (4,), apex, foot_radius,
 *                t (4,) or (M, 4)) -> (pos, vel, acc), each t.shape + (3,) */
static PyObject *swing_evaluate(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"coeffs", "t0", "tau", "t_total", "z_ground", "planned"};
    static const npy_intp sizes[] = {4 * 6 * 2, 4, 4, 4, 4, 4};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_BOOL};
    PyArrayObject *in[6];
    if (nargs != 9) {
        PyErr_Format(PyExc_TypeError, "swing_evaluate() takes 9 arguments (%zd given)", nargs);
        return NULL;
    }
    double apex = PyFloat_AsDouble(args[6]), foot_radius = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) return NULL;
    PyArrayObject *t_arr = (PyArrayObject *)PyArray_FROM_OTF(args[8], NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (t_arr == NULL) return NULL;
    int nd = PyArray_NDIM(t_arr);
    if (nd < 1 || nd > 2 || PyArray_DIM(t_arr, nd - 1) != 4) {
        PyErr_SetString(PyExc_ValueError, "t must have shape (4,) or (M, 4)");
        Py_DECREF(t_arr);
        return NULL;
    }
    if (parse_arrays(args, in, types, sizes, names, 6) < 0) {
        Py_DECREF(t_arr);
        return NULL;
    }
    const double *coeffs = DATA(in[0]), *t0 = DATA(in[1]), *tau = DATA(in[2]), *T_total = DATA(in[3]);
    const double *z_ground = DATA(in[4]), *t = DATA(t_arr);
    const npy_bool *planned = (const npy_bool *)PyArray_DATA(in[5]);
    /* per foot: the swing duration (1 where none is planned), z = z0 + k u^3 with k = h/(T/2)^6 */
    double T[4], kz[4], z_off[4];
    for (int f = 0; f < 4; f++) {
        int ok = planned[f] && T_total[f] > 0.0;
        T[f] = ok ? T_total[f] : 1.0;
        double T3 = T[f] * T[f] * T[f];
        kz[f] = ok ? 64.0 * apex / (T3 * T3) : 0.0;
        z_off[f] = planned[f] ? z_ground[f] + foot_radius : 0.0;
    }
    npy_intp dims[3] = {nd == 2 ? PyArray_DIM(t_arr, 0) : 4, 4, 3};
    npy_intp *shape = nd == 2 ? dims : dims + 1;
    PyArrayObject *out[3];
    for (int i = 0; i < 3; i++) {
        out[i] = (PyArrayObject *)PyArray_SimpleNew(nd + 1, shape, NPY_DOUBLE);
        if (out[i] == NULL) {
            for (int k = 0; k < i; k++) Py_DECREF(out[k]);
            release(in, 6);
            Py_DECREF(t_arr);
            return NULL;
        }
    }
    double *pos = PyArray_DATA(out[0]), *vel = PyArray_DATA(out[1]), *acc = PyArray_DATA(out[2]);
    npy_intp n = PyArray_SIZE(t_arr);
    for (npy_intp e = 0; e < n; e++) {
        int f = (int)(e % 4);
        /* xy: the quintic in the time since the replan, held at the target after its end */
        double s = t[e] - t0[f];
        s = s > 0.0 ? s : 0.0;
        s = s < tau[f] ? s : tau[f];
        const double *c = coeffs + 12 * f;
        double *p = pos + 3 * e, *v = vel + 3 * e, *a = acc + 3 * e;
        for (int k = 0; k < 2; k++) {          /* Horner: x, x' and x'' of sum_j c_j s^j */
            double x = c[10 + k], dx = 5.0 * c[10 + k], ddx = 20.0 * c[10 + k];
            for (int j = 4; j >= 0; j--) {
                x = x * s + c[2 * j + k];
                if (j >= 1) dx = dx * s + j * c[2 * j + k];
                if (j >= 2) ddx = ddx * s + j * (j - 1) * c[2 * j + k];
            }
            p[k] = x;
            v[k] = dx;
            a[k] = ddx;
        }
        /* z on the whole swing, zero height and vertical speed at both ends */
        double tz = t[e] > 0.0 ? t[e] : 0.0;
        tz = tz < T[f] ? tz : T[f];
        double u = tz * (T[f] - tz), du = T[f] - 2.0 * tz, k = kz[f], u2 = u * u;
        p[2] = z_off[f] + k * u2 * u;
        v[2] = 3.0 * k * u2 * du;
        a[2] = 6.0 * k * u * (du * du - u);
    }
    release(in, 6);
    Py_DECREF(t_arr);
    return Py_BuildValue("(NNN)", out[0], out[1], out[2]);
}

static PyMethodDef methods[] = {
    {"reference", (PyCFunction)(void (*)(void))reference, METH_FASTCALL,
     "reference(p0, yaw0, cmd, n, dt, height, shoulders, v_shift_gain) -> (x_ref (n+1, 12), shoulders (n+1, 4, 2))"},
    {"footholds", (PyCFunction)(void (*)(void))footholds, METH_FASTCALL,
     "footholds(base, yaw, v, wz, cmd, shoulders, t_stance, t_remaining, height, k, max_offset, g) -> (..., 4, 2)"},
    {"swing_fit", (PyCFunction)(void (*)(void))swing_fit, METH_FASTCALL,
     "swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs (4, 6, 2), tau (4,))"},
    {"swing_evaluate", (PyCFunction)(void (*)(void))swing_evaluate, METH_FASTCALL,
     "swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t) -> (pos, vel, acc)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mpc._native",
                                    "The MPC cycle's arithmetic in C (references, footholds, swing trajectories).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    return PyModule_Create(&module);
}
