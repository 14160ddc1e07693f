/* mpc._native: the numeric kernels of the control stack in C (the 1 kHz tick and the MPC cycle).
 *
 * Each function is one Python call where numpy took dozens of small ones:
 *
 *   kinematics(model, state (37,): SimState.vector's layout)
 *       -> (foot_pos (4,3), foot_vel (4,3), leg_jacobians (4,3,3), gravity (12,),
 *           com (3,), rotation (3,3), base_pos (3,))
 *   leg_torques(foot_pos, foot_vel, leg_jacobians, gravity, pos_ref, vel_ref,
 *               stance_force, stance, kp, kd, limit) -> tau (12,)
 *   reference(p0, yaw0, cmd, n, dt, height, shoulders, v_shift_gain) -> (x_ref, shoulders)
 *       (mpc.references.reference_unchecked: the constant-twist reference of the horizon)
 *   footholds(base, yaw, v, wz, cmd, shoulders, t_stance, t_remaining, height, k,
 *             max_offset, g) -> (..., 4, 2)   (mpc.heuristic.footholds_unchecked)
 *   swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs, tau)
 *   swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t)
 *       -> (pos, vel, acc)   (mpc.swing.SwingTrajectory: its fit and the references of a
 *       whole MPC node)
 *   state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,)
 *       (envs.sim.Solo12Sim.state: PyBullet's tuples as one array)
 *
 * `model` is the flat float64 vector that envs.kinematics.Kinematics builds from the
 * pinocchio model at construction (layout below): the robot's numbers come from the URDF
 * through pinocchio, never from this file. Solo-12 is a free-floating base with four
 * serial legs of three revolute joints, each about one axis of its own frame; that tree is
 * all this code handles, and Kinematics checks the model has that shape.
 *
 * Why C: numpy spent most of these functions' time in per-call overheads on 3- to
 * 36-element arrays (kinematics and control law ~40 us a tick, references, footholds and
 * swing ~200 us a cycle; docs/results.md, "Env throughput per core"); each kernel takes
 * 0.3-2 us. Each Python caller keeps its signature and argument checks. The results equal
 * pinocchio's computeJointJacobians / getFrameJacobian / computeGeneralizedGravity /
 * centerOfMass (tests/test_kinematics.py) and the numpy formulas they replaced (tests of
 * the controller, references, heuristic and swing) to rounding. The kernels do not check
 * finiteness (the callers do, except swing_fit, which names a non-finite input itself) and
 * let a NaN through (leg_torques' clip is written with comparisons so that the simulator
 * sees it and refuses it).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* model vector layout */
enum { M_GRAVITY = 0, M_BASE_MASS = 3, M_BASE_LEVER = 4, M_LEGS = 7 };
/* per joint: placement in the parent joint's frame (rotation row-major, translation),
 * axis index (0 x, 1 y, 2 z), mass and centre of mass (lever) of the body it moves */
enum { J_ROT = 0, J_TRANS = 9, J_AXIS = 12, J_MASS = 13, J_LEVER = 14, J_SIZE = 17 };
/* per leg: three joints, then the foot frame's translation in the last joint's frame */
enum { L_FOOT = 3 * J_SIZE, L_SIZE = 3 * J_SIZE + 3 };
#define MODEL_SIZE (M_LEGS + 4 * L_SIZE)

/* ------------------------------------------------------------------ small 3-vector math */
static void matvec(const double *R, const double *v, double *out) {
    for (int i = 0; i < 3; i++) out[i] = R[3 * i] * v[0] + R[3 * i + 1] * v[1] + R[3 * i + 2] * v[2];
}

static void matmul(const double *A, const double *B, double *out) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

static void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static double dot(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* R = Rp * rot(axis, angle): a revolute joint about one axis of its own frame */
static void joint_rotation(const double *Rp, int axis, double angle, double *R) {
    double c = cos(angle), s = sin(angle), J[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    int a = (axis + 1) % 3, b = (axis + 2) % 3;   /* the plane the joint rotates */
    J[3 * a + a] = c; J[3 * a + b] = -s;
    J[3 * b + a] = s; J[3 * b + b] = c;
    matmul(Rp, J, R);
}

/* --------------------------------------------------------------------- argument parsing */
/* A C-contiguous float64 (or bool) view of `obj` with exactly n values (new reference). */
static PyArrayObject *as_array(PyObject *obj, int typenum, npy_intp n, const char *name) {
    PyArrayObject *a = (PyArrayObject *)PyArray_FROM_OTF(obj, typenum, NPY_ARRAY_IN_ARRAY);
    if (a == NULL) return NULL;
    if (PyArray_SIZE(a) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd values, got %zd", name, (Py_ssize_t)n,
                     (Py_ssize_t)PyArray_SIZE(a));
        Py_DECREF(a);
        return NULL;
    }
    return a;
}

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

static int parse_arrays(PyObject *const *objs, PyArrayObject **arrs, const int *types, const npy_intp *sizes,
                        const char *const *names, int count) {
    for (int i = 0; i < count; i++) {
        arrs[i] = as_array(objs[i], types[i], sizes[i], names[i]);
        if (arrs[i] == NULL) {
            for (int k = 0; k < i; k++) Py_DECREF(arrs[k]);
            return -1;
        }
    }
    return 0;
}

static void release(PyArrayObject **arrs, int count) {
    for (int i = 0; i < count; i++) Py_DECREF(arrs[i]);
}

#define DATA(a) ((const double *)PyArray_DATA(a))

/* ------------------------------------------------------------------------- kinematics */
static PyObject *kinematics(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"model", "state"};
    static const npy_intp sizes[] = {MODEL_SIZE, 37};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE};
    PyArrayObject *in[2];
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "kinematics() takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    if (parse_arrays(args, in, types, sizes, names, 2) < 0) return NULL;
    /* the state in SimState.vector's layout: base pos 3, quat 4 (x y z w), linear and
     * angular velocity 3 + 3 (world), joint positions 12, joint velocities 12 */
    const double *model = DATA(in[0]), *st = DATA(in[1]);
    const double *pb = st, *quat = st + 3, *vb = st + 7, *wb = st + 10, *q = st + 13, *dq = st + 25;

    npy_intp d43[2] = {4, 3}, d433[3] = {4, 3, 3}, d12[1] = {12}, d3[1] = {3}, d33[2] = {3, 3};
    PyArrayObject *out[7] = {
        (PyArrayObject *)PyArray_SimpleNew(2, d43, NPY_DOUBLE), (PyArrayObject *)PyArray_SimpleNew(2, d43, NPY_DOUBLE),
        (PyArrayObject *)PyArray_SimpleNew(3, d433, NPY_DOUBLE), (PyArrayObject *)PyArray_SimpleNew(1, d12, NPY_DOUBLE),
        (PyArrayObject *)PyArray_SimpleNew(1, d3, NPY_DOUBLE), (PyArrayObject *)PyArray_SimpleNew(2, d33, NPY_DOUBLE),
        (PyArrayObject *)PyArray_SimpleNew(1, d3, NPY_DOUBLE)};
    for (int i = 0; i < 7; i++) {
        if (out[i] == NULL) {
            for (int k = 0; k < 7; k++) Py_XDECREF(out[k]);
            release(in, 2);
            return NULL;
        }
    }
    double *foot_pos = PyArray_DATA(out[0]), *foot_vel = PyArray_DATA(out[1]), *leg_jac = PyArray_DATA(out[2]);
    double *gravity = PyArray_DATA(out[3]), *com = PyArray_DATA(out[4]), *Rb = PyArray_DATA(out[5]);
    double *base_pos = PyArray_DATA(out[6]);

    /* base rotation of the quaternion x y z w as given (pinocchio does not normalise either) */
    double x = quat[0], y = quat[1], z = quat[2], w = quat[3];
    Rb[0] = 1 - 2 * (y * y + z * z); Rb[1] = 2 * (x * y - z * w);     Rb[2] = 2 * (x * z + y * w);
    Rb[3] = 2 * (x * y + z * w);     Rb[4] = 1 - 2 * (x * x + z * z); Rb[5] = 2 * (y * z - x * w);
    Rb[6] = 2 * (x * z - y * w);     Rb[7] = 2 * (y * z + x * w);     Rb[8] = 1 - 2 * (x * x + y * y);
    for (int i = 0; i < 3; i++) base_pos[i] = pb[i];

    const double *g_vec = model + M_GRAVITY;
    double mass_total = model[M_BASE_MASS], mc_total[3];
    matvec(Rb, model + M_BASE_LEVER, mc_total);
    for (int i = 0; i < 3; i++) mc_total[i] = mass_total * (pb[i] + mc_total[i]);

    for (int leg = 0; leg < 4; leg++) {
        const double *L = model + M_LEGS + leg * L_SIZE;
        double Rj[3][9], pj[3][3], zj[3][3], cj[3][3], mj[3];
        const double *R_par = Rb, *p_par = pb;
        for (int k = 0; k < 3; k++) {
            const double *J = L + k * J_SIZE;
            double Rp[9], t[3];
            int axis = (int)J[J_AXIS];
            matmul(R_par, J + J_ROT, Rp);
            matvec(R_par, J + J_TRANS, t);
            for (int i = 0; i < 3; i++) {
                pj[k][i] = p_par[i] + t[i];
                zj[k][i] = Rp[3 * i + axis];   /* the joint axis in the world, before its rotation */
            }
            joint_rotation(Rp, axis, q[3 * leg + k], Rj[k]);
            matvec(Rj[k], J + J_LEVER, cj[k]);
            mj[k] = J[J_MASS];
            for (int i = 0; i < 3; i++) cj[k][i] += pj[k][i];
            R_par = Rj[k];
            p_par = pj[k];
        }
        double *pf = foot_pos + 3 * leg, *vf = foot_vel + 3 * leg, *Jl = leg_jac + 9 * leg, lever[3];
        matvec(Rj[2], L + L_FOOT, lever);
        for (int i = 0; i < 3; i++) pf[i] = pj[2][i] + lever[i];

        /* v_foot = v_base + w x (p_foot - p_base) + sum_k (z_k x (p_foot - p_k)) dq_k */
        double r[3], col[3];
        for (int i = 0; i < 3; i++) r[i] = pf[i] - pb[i];
        cross(wb, r, vf);
        for (int i = 0; i < 3; i++) vf[i] += vb[i];
        for (int k = 0; k < 3; k++) {
            for (int i = 0; i < 3; i++) r[i] = pf[i] - pj[k][i];
            cross(zj[k], r, col);
            for (int i = 0; i < 3; i++) {
                Jl[3 * i + k] = col[i];
                vf[i] += col[i] * dq[3 * leg + k];
            }
        }

        /* g_k = -z_k . ((c_sub - p_k) x m_sub g): the subtree below joint k held against gravity */
        double m_sub = 0.0, mc_sub[3] = {0, 0, 0};
        for (int k = 2; k >= 0; k--) {
            m_sub += mj[k];
            for (int i = 0; i < 3; i++) mc_sub[i] += mj[k] * cj[k][i];
            double d[3], torque[3];
            for (int i = 0; i < 3; i++) d[i] = mc_sub[i] - m_sub * pj[k][i];
            cross(d, g_vec, torque);
            gravity[3 * leg + k] = -dot(zj[k], torque);
        }
        mass_total += m_sub;
        for (int i = 0; i < 3; i++) mc_total[i] += mc_sub[i];
    }
    for (int i = 0; i < 3; i++) com[i] = mc_total[i] / mass_total;
    release(in, 2);
    return Py_BuildValue("(NNNNNNN)", out[0], out[1], out[2], out[3], out[4], out[5], out[6]);
}

/* ------------------------------------------------------------------------ leg torques */
static PyObject *leg_torques(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"foot_pos", "foot_vel", "leg_jacobians", "gravity",
                                        "pos_ref", "vel_ref", "stance_force", "stance"};
    static const npy_intp sizes[] = {12, 12, 36, 12, 12, 12, 12, 4};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE,
                                NPY_DOUBLE, NPY_DOUBLE, NPY_DOUBLE, NPY_BOOL};
    PyArrayObject *in[8];
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "leg_torques() takes 11 arguments (%zd given)", nargs);
        return NULL;
    }
    double kp = PyFloat_AsDouble(args[8]), kd = PyFloat_AsDouble(args[9]), lim = PyFloat_AsDouble(args[10]);
    if (PyErr_Occurred()) return NULL;
    if (parse_arrays(args, in, types, sizes, names, 8) < 0) return NULL;
    const double *fp = DATA(in[0]), *fv = DATA(in[1]), *J = DATA(in[2]), *g = DATA(in[3]);
    const double *pr = DATA(in[4]), *vr = DATA(in[5]), *fs = DATA(in[6]);
    const npy_bool *stance = (const npy_bool *)PyArray_DATA(in[7]);

    npy_intp d12[1] = {12};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(1, d12, NPY_DOUBLE);
    if (out == NULL) {
        release(in, 8);
        return NULL;
    }
    double *tau = PyArray_DATA(out), a[12];
    int over = 0;
    for (int leg = 0; leg < 4; leg++) {
        /* stance legs take the MPC's force, swing legs a world-frame PD on the swing reference */
        double f[3];
        for (int i = 0; i < 3; i++) {
            int e = 3 * leg + i;
            f[i] = stance[leg] ? fs[e] : kp * (pr[e] - fp[e]) + kd * (vr[e] - fv[e]);
        }
        const double *Jl = J + 9 * leg;
        for (int k = 0; k < 3; k++) {
            int e = 3 * leg + k;
            a[e] = f[0] * Jl[k] + f[1] * Jl[3 + k] + f[2] * Jl[6 + k];   /* (J^T f)_k */
            tau[e] = a[e] + g[e];
            if (fabs(tau[e]) > lim) over = 1;
        }
    }
    if (over) {
        /* Each leg's J^T f shrunk by the largest s in [0, 1] that brings its joints within
         * +-lim with gravity compensation kept: the foot force keeps its direction, where a
         * per-joint clip bends it. A leg whose gravity torque alone exceeds the limit is
         * left to the clip below. */
        for (int leg = 0; leg < 4; leg++) {
            double s = 1.0;
            for (int k = 0; k < 3; k++) {
                int e = 3 * leg + k;
                double mag = fabs(a[e]);
                if (mag > 1e-12) {
                    double room = lim - (a[e] > 0 ? g[e] : -g[e]);   /* |s a + g| <= lim <=> s |a| <= room */
                    double ratio = room / mag;
                    if (ratio < s) s = ratio;
                }
            }
            if (s < 0.0) s = 0.0;
            for (int k = 0; k < 3; k++) tau[3 * leg + k] = s * a[3 * leg + k] + g[3 * leg + k];
        }
    }
    for (int e = 0; e < 12; e++) {
        /* comparisons, not fmin/fmax: a NaN passes through for the simulator to refuse */
        if (tau[e] > lim) tau[e] = lim;
        else if (tau[e] < -lim) tau[e] = -lim;
    }
    release(in, 8);
    return (PyObject *)out;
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

/* ----------------------------------------------------------------------- simulator state */
/* state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,): PyBullet's
 * tuples (getBasePositionAndOrientation, getBaseVelocity, getJointStates: per joint
 * (q, dq, reaction, torque)) as one float array [pos 3, quat 4, lin 3, ang 3, q 12, dq 12] */
static int floats_into(PyObject *seq, Py_ssize_t n, double *out, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd values, got %zd", name, n, PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *state_vector(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "state_vector() takes 5 arguments (%zd given)", nargs);
        return NULL;
    }
    npy_intp d[1] = {37};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(1, d, NPY_DOUBLE);
    if (out == NULL) return NULL;
    double *v = PyArray_DATA(out);
    static const char *const names[] = {"base_pos", "base_quat", "lin_vel", "ang_vel"};
    static const Py_ssize_t sizes[] = {3, 4, 3, 3};
    double *at = v;
    for (int i = 0; i < 4; i++) {
        if (floats_into(args[i], sizes[i], at, names[i]) < 0) {
            Py_DECREF(out);
            return NULL;
        }
        at += sizes[i];
    }
    PyObject *joints = PySequence_Fast(args[4], "joint_states");
    if (joints == NULL || PySequence_Fast_GET_SIZE(joints) != 12) {
        if (joints != NULL) PyErr_SetString(PyExc_ValueError, "joint_states must have 12 entries");
        Py_XDECREF(joints);
        Py_DECREF(out);
        return NULL;
    }
    PyObject **items = PySequence_Fast_ITEMS(joints);
    for (int j = 0; j < 12; j++) {
        PyObject *js = items[j];
        if (!PyTuple_Check(js) || PyTuple_GET_SIZE(js) < 2) {
            PyErr_SetString(PyExc_ValueError, "joint_states entries must be (q, dq, ...) tuples");
            Py_DECREF(joints);
            Py_DECREF(out);
            return NULL;
        }
        v[13 + j] = PyFloat_AsDouble(PyTuple_GET_ITEM(js, 0));
        v[25 + j] = PyFloat_AsDouble(PyTuple_GET_ITEM(js, 1));
    }
    Py_DECREF(joints);
    if (PyErr_Occurred()) {
        Py_DECREF(out);
        return NULL;
    }
    return (PyObject *)out;
}

static PyMethodDef methods[] = {
    {"kinematics", (PyCFunction)(void (*)(void))kinematics, METH_FASTCALL,
     "kinematics(model, state (37,)) -> "
     "(foot_pos, foot_vel, leg_jacobians, gravity, com, rotation, base_pos)"},
    {"leg_torques", (PyCFunction)(void (*)(void))leg_torques, METH_FASTCALL,
     "leg_torques(foot_pos, foot_vel, leg_jacobians, gravity, pos_ref, vel_ref, stance_force, "
     "stance, kp, kd, limit) -> tau (12,)"},
    {"reference", (PyCFunction)(void (*)(void))reference, METH_FASTCALL,
     "reference(p0, yaw0, cmd, n, dt, height, shoulders, v_shift_gain) -> (x_ref (n+1, 12), shoulders (n+1, 4, 2))"},
    {"footholds", (PyCFunction)(void (*)(void))footholds, METH_FASTCALL,
     "footholds(base, yaw, v, wz, cmd, shoulders, t_stance, t_remaining, height, k, max_offset, g) -> (..., 4, 2)"},
    {"state_vector", (PyCFunction)(void (*)(void))state_vector, METH_FASTCALL,
     "state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,)"},
    {"swing_fit", (PyCFunction)(void (*)(void))swing_fit, METH_FASTCALL,
     "swing_fit(t_elapsed, t_total, pos0, vel0, acc0, target, min_remaining) -> (coeffs (4, 6, 2), tau (4,))"},
    {"swing_evaluate", (PyCFunction)(void (*)(void))swing_evaluate, METH_FASTCALL,
     "swing_evaluate(coeffs, t0, tau, t_total, z_ground, planned, apex, foot_radius, t) -> (pos, vel, acc)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mpc._native",
                                    "The control tick's arithmetic in C (kinematics, leg torques, swing references).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddIntConstant(m, "MODEL_SIZE", MODEL_SIZE) < 0 || PyModule_AddIntConstant(m, "JOINT_SIZE", J_SIZE) < 0 ||
        PyModule_AddIntConstant(m, "LEG_SIZE", L_SIZE) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
