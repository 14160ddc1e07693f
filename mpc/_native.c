/* mpc._native: the numeric kernels of the MPC cycle in C.
 *
 * Each function is one Python call where numpy took dozens of small ones:
 *
 *   arc_displacement(yaw0, v_xy, wz, t) -> (..., 2)
 *       (mpc.references.arc_displacement: the constant-twist arc, the one definition of it,
 *       which the two kernels below use too)
 *   reference(p0, yaw0, command, n, dt, height, shoulders, v_shift_gain) -> (x_ref, shoulders)
 *       (mpc.references.ReferenceHorizon.build: the constant-twist reference of the horizon)
 *   footholds(base_xy, yaw, v_world, wz, command, shoulders, t_stance, t_remaining, height, k,
 *             max_offset, g) -> (..., 4, 2)   (mpc.heuristic.FootholdHeuristic.footholds)
 *   swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs, tau)
 *   swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t)
 *       -> (pos, vel, acc)   (mpc.swing.SwingTrajectory: its fit and the references of a
 *       whole MPC node)
 *
 * Why C: numpy spent most of these functions' time in per-call overheads on 3- to
 * 36-element arrays (references, footholds and swing ~200 us a cycle; docs/results.md,
 * "Env throughput per core"); each kernel takes 0.3-2 us. The results equal the numpy
 * formulas they replaced (tests of the references, heuristic and swing) to rounding.
 * reference and footholds check the arguments that change every call (shapes, finiteness,
 * signs) and raise ValueError naming the Python argument; the constant ones (horizon,
 * shoulders, gains) are validated once by the Python structures that hold them
 * (ReferenceHorizon, FootholdHeuristic). swing_fit names a non-finite input itself;
 * arc_displacement propagates NaN like the numpy formula. The robot's kernels of the 1 kHz
 * tick (kinematics, leg torques, simulator state) are in envs/_native.c; the argument
 * parsing both use is in native_common.h.
 */
#include "native_common.h"

/* --------------------------------------------------------------------- argument parsing */
/* 1 if the n values are all finite. */
static int all_finite(const double *x, npy_intp n) {
    for (npy_intp i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* A finite Python float (ValueError naming it otherwise; -1.0 with the error set). */
static double finite_double(PyObject *obj, const char *name, int *ok) {
    double x = PyFloat_AsDouble(obj);
    if (x == -1.0 && PyErr_Occurred()) {
        *ok = 0;
        return x;
    }
    if (!isfinite(x)) {
        PyErr_Format(PyExc_ValueError, "%s must be finite, got %R", name, obj);
        *ok = 0;
    }
    return x;
}

/* A C-contiguous float64 view of a finite planar point or vector given with 2 or 3 values
 * (new reference; the xy are used). */
static PyArrayObject *as_xy(PyObject *obj, const char *name) {
    PyArrayObject *a = (PyArrayObject *)PyArray_FROM_OTF(obj, NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (a == NULL) return NULL;
    if (PyArray_SIZE(a) != 2 && PyArray_SIZE(a) != 3) {
        PyErr_Format(PyExc_ValueError, "%s must be a finite vector of length 2 or 3, got %zd values", name,
                     (Py_ssize_t)PyArray_SIZE(a));
        Py_DECREF(a);
        return NULL;
    }
    if (!all_finite(DATA(a), PyArray_SIZE(a))) {
        PyErr_Format(PyExc_ValueError, "%s must be a finite vector of length 2 or 3, got a non-finite value", name);
        Py_DECREF(a);
        return NULL;
    }
    return a;
}

/* A C-contiguous float64 view of a finite velocity command (vx, vy, wz) (new reference). */
static PyArrayObject *as_command(PyObject *obj) {
    PyArrayObject *a = (PyArrayObject *)PyArray_FROM_OTF(obj, NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (a == NULL) return NULL;
    if (PyArray_SIZE(a) != 3 || !all_finite(DATA(a), 3)) {
        PyErr_Format(PyExc_ValueError, "command must be a finite (vx, vy, wz) vector of 3 values, got %R", obj);
        Py_DECREF(a);
        return NULL;
    }
    return a;
}

/* 1 if every time (s) in `a` is finite and >= 0, else 0 with a ValueError naming `name`. */
static int times_ok(PyArrayObject *a, const char *name) {
    const double *x = DATA(a);
    for (npy_intp i = 0; i < PyArray_SIZE(a); i++)
        if (!(x[i] >= 0.0 && isfinite(x[i]))) {
            PyObject *value = PyFloat_FromDouble(x[i]);
            if (value != NULL) {
                PyErr_Format(PyExc_ValueError, "%s must be finite and >= 0 (s), got %R", name, value);
                Py_DECREF(value);
            }
            return 0;
        }
    return 1;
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

static PyObject *arc_displacement(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    /* arc_displacement(yaw0 (...), v_xy (..., 2), wz (...), t (...)) -> (..., 2), the four
     * broadcast against each other (v_xy without its last axis) */
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "arc_displacement() takes 4 arguments (%zd given)", nargs);
        return NULL;
    }
    PyArrayObject *v = (PyArrayObject *)PyArray_FROM_OTF(args[1], NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (v == NULL) return NULL;
    int nd = PyArray_NDIM(v);
    if (nd < 1 || PyArray_DIM(v, nd - 1) != 2) {
        PyErr_SetString(PyExc_ValueError, "v_xy must have shape (..., 2)");
        Py_DECREF(v);
        return NULL;
    }
    /* the x components as an array of shape v.shape[:-1]; y is the next double (contiguous) */
    PyObject *vx = PyArray_NewFromDescr(&PyArray_Type, PyArray_DescrFromType(NPY_DOUBLE), nd - 1, PyArray_DIMS(v),
                                        PyArray_STRIDES(v), PyArray_DATA(v), 0, NULL);
    if (vx == NULL) {
        Py_DECREF(v);
        return NULL;
    }
    Py_INCREF(v);
    if (PyArray_SetBaseObject((PyArrayObject *)vx, (PyObject *)v) < 0) {   /* steals the reference */
        Py_DECREF(vx);
        Py_DECREF(v);
        return NULL;
    }
    PyObject *scalars[3] = {NULL, NULL, NULL};
    PyObject *multi = NULL, *out = NULL;
    for (int i = 0; i < 3; i++) {
        scalars[i] = PyArray_FROM_OTF(args[i == 0 ? 0 : i + 1], NPY_DOUBLE, 0);
        if (scalars[i] == NULL) goto done;
    }
    multi = PyArray_MultiIterNew(4, scalars[0], vx, scalars[1], scalars[2]);
    if (multi == NULL) goto done;
    {
        PyArrayMultiIterObject *it = (PyArrayMultiIterObject *)multi;
        int ndim = PyArray_MultiIter_NDIM(it);
        npy_intp shape[NPY_MAXDIMS + 1];
        if (ndim >= NPY_MAXDIMS) {
            PyErr_SetString(PyExc_ValueError, "arc_displacement: too many dimensions");
            goto done;
        }
        for (int i = 0; i < ndim; i++) shape[i] = PyArray_MultiIter_DIMS(it)[i];
        shape[ndim] = 2;
        out = PyArray_SimpleNew(ndim + 1, shape, NPY_DOUBLE);
        if (out == NULL) goto done;
        double *o = PyArray_DATA((PyArrayObject *)out);
        while (PyArray_MultiIter_NOTDONE(it)) {
            const double *px = (const double *)PyArray_MultiIter_DATA(it, 1);
            arc(*(const double *)PyArray_MultiIter_DATA(it, 0), px[0], px[1],
                *(const double *)PyArray_MultiIter_DATA(it, 2), *(const double *)PyArray_MultiIter_DATA(it, 3), o);
            o += 2;
            PyArray_MultiIter_NEXT(it);
        }
    }
done:
    Py_XDECREF(multi);
    for (int i = 0; i < 3; i++) Py_XDECREF(scalars[i]);
    Py_DECREF(vx);
    Py_DECREF(v);
    return out;
}

static PyObject *reference(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    /* reference(p0 (2|3,), yaw0, command (3,), n, dt, height, shoulders (4, 2), v_shift_gain);
     * p0, yaw0 and command are checked here, the rest by ReferenceHorizon */
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "reference() takes 8 arguments (%zd given)", nargs);
        return NULL;
    }
    int ok = 1;
    double yaw0 = finite_double(args[1], "yaw0", &ok);
    if (!ok) return NULL;
    double dt = PyFloat_AsDouble(args[4]), height = PyFloat_AsDouble(args[5]), gain = PyFloat_AsDouble(args[7]);
    Py_ssize_t n = PyLong_AsSsize_t(args[3]);
    if (PyErr_Occurred()) return NULL;
    if (n < 1) {
        PyErr_Format(PyExc_ValueError, "n must be >= 1, got %zd", n);
        return NULL;
    }
    PyArrayObject *p0_arr = as_xy(args[0], "p0");
    if (p0_arr == NULL) return NULL;
    PyArrayObject *cmd_arr = as_command(args[2]);
    if (cmd_arr == NULL) {
        Py_DECREF(p0_arr);
        return NULL;
    }
    static const char *const names[] = {"shoulders"};
    static const npy_intp sizes[] = {8};
    static const int types[] = {NPY_DOUBLE};
    PyArrayObject *in[1];
    if (parse_arrays(args + 6, in, types, sizes, names, 1) < 0) {
        Py_DECREF(p0_arr);
        Py_DECREF(cmd_arr);
        return NULL;
    }
    const double *p0 = DATA(p0_arr), *cmd = DATA(cmd_arr), *sh = DATA(in[0]);
    npy_intp dx[2] = {n + 1, 12}, ds[3] = {n + 1, 4, 2};
    PyArrayObject *x_ref_arr = (PyArrayObject *)PyArray_ZEROS(2, dx, NPY_DOUBLE, 0);
    PyArrayObject *sh_arr = (PyArrayObject *)PyArray_SimpleNew(3, ds, NPY_DOUBLE);
    if (x_ref_arr == NULL || sh_arr == NULL) {
        Py_XDECREF(x_ref_arr);
        Py_XDECREF(sh_arr);
        Py_DECREF(p0_arr);
        Py_DECREF(cmd_arr);
        release(in, 1);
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
    Py_DECREF(cmd_arr);
    release(in, 1);
    return Py_BuildValue("(NN)", x_ref_arr, sh_arr);
}

static PyObject *footholds(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    /* footholds(base_xy (2|3,), yaw, v_world (2|3,), wz, command (3,), shoulders (4, 2),
     *           t_stance () or (4,), t_remaining () or (..., 4), height, k, max_offset, g)
     *   -> (4, 2) or (..., 4, 2); the state, command and times are checked here, the
     * shoulders and gains by FootholdHeuristic */
    if (nargs != 12) {
        PyErr_Format(PyExc_TypeError, "footholds() takes 12 arguments (%zd given)", nargs);
        return NULL;
    }
    int ok = 1;
    double yaw = finite_double(args[1], "yaw", &ok);
    double wz = ok ? finite_double(args[3], "wz", &ok) : 0.0;
    if (!ok) return NULL;
    double height = PyFloat_AsDouble(args[8]), gain = PyFloat_AsDouble(args[9]);
    double max_offset = PyFloat_AsDouble(args[10]), g = PyFloat_AsDouble(args[11]);
    if (PyErr_Occurred()) return NULL;
    /* base, v, command, shoulders, t_stance, t_remaining */
    PyArrayObject *in[6] = {NULL, NULL, NULL, NULL, NULL, NULL};
    PyArrayObject *out_arr = NULL;
    if ((in[0] = as_xy(args[0], "base_xy")) == NULL || (in[1] = as_xy(args[2], "v_world")) == NULL ||
        (in[2] = as_command(args[4])) == NULL)
        goto done;
    if ((in[3] = as_array(args[5], NPY_DOUBLE, 8, "shoulders")) == NULL) goto done;
    in[4] = (PyArrayObject *)PyArray_FROM_OTF(args[6], NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (in[4] == NULL) goto done;
    npy_intp n_ts = PyArray_SIZE(in[4]);
    if (!(n_ts == 4 || (n_ts == 1 && PyArray_NDIM(in[4]) == 0))) {
        PyErr_Format(PyExc_ValueError, "t_stance must be a scalar or a (4,) array, got %zd values", (Py_ssize_t)n_ts);
        goto done;
    }
    if (!times_ok(in[4], "t_stance")) goto done;
    in[5] = (PyArrayObject *)PyArray_FROM_OTF(args[7], NPY_DOUBLE, NPY_ARRAY_IN_ARRAY);
    if (in[5] == NULL) goto done;
    int nd = PyArray_NDIM(in[5]);
    if (nd > 0 && PyArray_DIM(in[5], nd - 1) != 4) {
        PyErr_SetString(PyExc_ValueError, "t_remaining must be a scalar or a (..., 4) array");
        goto done;
    }
    if (!times_ok(in[5], "t_remaining")) goto done;
    npy_intp shape[NPY_MAXDIMS + 1] = {4, 2};
    if (nd > 0) {
        if (nd >= NPY_MAXDIMS) {
            PyErr_SetString(PyExc_ValueError, "t_remaining has too many dimensions");
            goto done;
        }
        for (int i = 0; i < nd; i++) shape[i] = PyArray_DIM(in[5], i);
        shape[nd] = 2;
    }
    out_arr = (PyArrayObject *)PyArray_SimpleNew(nd > 0 ? nd + 1 : 2, shape, NPY_DOUBLE);
    if (out_arr == NULL) goto done;
    const double *base = DATA(in[0]), *v = DATA(in[1]), *cmd = DATA(in[2]), *sh = DATA(in[3]);
    const double *ts_in = DATA(in[4]), *tr_in = DATA(in[5]);
    double ts[4], tr_scalar[4];
    for (int i = 0; i < 4; i++) {
        ts[i] = ts_in[n_ts == 4 ? i : 0];
        tr_scalar[i] = tr_in[0];
    }
    const double *tr = nd > 0 ? tr_in : tr_scalar;
    double *out = PyArray_DATA(out_arr);
    /* the measured velocity in the horizontal frame, and the touchdown offsets from the shoulders */
    double cy = cos(-yaw), sy = sin(-yaw);
    double vh[2] = {cy * v[0] - sy * v[1], sy * v[0] + cy * v[1]};
    double w_cmd = cmd[2], cross[2] = {vh[1] * w_cmd, -vh[0] * w_cmd}, capture = 0.5 * sqrt(height / g);
    double local[8];
    for (int i = 0; i < 4; i++)
        for (int a = 0; a < 2; a++) {
            double o = (0.5 * ts[i]) * vh[a] + gain * (vh[a] - cmd[a]) + capture * cross[a];
            o = o > max_offset ? max_offset : (o < -max_offset ? -max_offset : o);
            local[2 * i + a] = sh[2 * i + a] + o;
        }
    /* carried along the base's arc over the remaining swing, then into the world */
    double cw = cos(yaw), sw = sin(yaw);
    npy_intp m = nd > 0 ? PyArray_SIZE(in[5]) : 4;
    for (npy_intp e = 0; e < m; e++) {
        int i = (int)(e % 4);
        double t = tr[e], d[2], c = cos(wz * t), s = sin(wz * t);
        arc(0.0, vh[0], vh[1], wz, t, d);
        double lx = d[0] + (c * local[2 * i] - s * local[2 * i + 1]);
        double ly = d[1] + (s * local[2 * i] + c * local[2 * i + 1]);
        out[2 * e] = base[0] + (cw * lx - sw * ly);
        out[2 * e + 1] = base[1] + (sw * lx + cw * ly);
    }
done:
    for (int i = 0; i < 6; i++) Py_XDECREF(in[i]);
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
    {"arc_displacement", (PyCFunction)(void (*)(void))arc_displacement, METH_FASTCALL,
     "arc_displacement(yaw0, v_xy, wz, t) -> (..., 2): the xy displacement of a constant twist"},
    {"reference", (PyCFunction)(void (*)(void))reference, METH_FASTCALL,
     "reference(p0, yaw0, command, n, dt, height, shoulders, v_shift_gain) -> (x_ref (n+1, 12), shoulders (n+1, 4, 2))"},
    {"footholds", (PyCFunction)(void (*)(void))footholds, METH_FASTCALL,
     "footholds(base_xy, yaw, v_world, wz, command, shoulders, t_stance, t_remaining, height, k, max_offset, g) -> (..., 4, 2)"},
    {"swing_fit", (PyCFunction)(void (*)(void))swing_fit, METH_FASTCALL,
     "swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs (4, 6, 2), tau (4,))"},
    {"swing_evaluate", (PyCFunction)(void (*)(void))swing_evaluate, METH_FASTCALL,
     "swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t) -> (pos, vel, acc)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mpc._native",
                                    "The MPC cycle's arithmetic in C (arc, references, footholds, swing trajectories).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    return PyModule_Create(&module);
}
