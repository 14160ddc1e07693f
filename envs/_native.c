/* envs._native: the robot's numeric kernels of the 1 kHz tick in C.
 *
 * Each function is one Python call where numpy took dozens of small ones:
 *
 *   kinematics(model, state (37,): SimState.vector's layout)
 *       -> (foot_pos (4,3), foot_vel (4,3), leg_jacobians (4,3,3), gravity (12,),
 *           com (3,), rotation (3,3), base_pos (3,))   (envs.kinematics.Kinematics.update)
 *   leg_torques(foot_pos, foot_vel, leg_jacobians, gravity, pos_ref, vel_ref,
 *               stance_force, stance, kp, kd, limit, kd_stance) -> tau (12,)   (envs.controller)
 *   state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,)
 *       (envs.sim.Solo12Sim.state: PyBullet's tuples as one array)
 *   quat_to_matrix(quat (4,): x y z w) -> rotation (3,3)   (envs.kinematics)
 *   STATE_LAYOUT: ((name, start, size), ...) of the state vector, the one definition
 *       envs.sim.STATE_SLICES is built from
 *
 * `model` is the flat float64 vector that envs.kinematics.Kinematics builds from the
 * pinocchio model at construction (layout below): the robot's numbers come from the URDF
 * through pinocchio, never from this file. Solo-12 is a free-floating base with four
 * serial legs of three revolute joints, each about one axis of its own frame; that tree is
 * all this code handles, and Kinematics checks the model has that shape.
 *
 * Why C: numpy spent most of these functions' time in per-call overheads on 3- to
 * 36-element arrays (kinematics and control law ~40 us a tick; docs/results.md, "Env
 * throughput per core"); each kernel takes 0.3-2 us. Each Python caller keeps its
 * signature and argument checks. The results equal pinocchio's computeJointJacobians /
 * getFrameJacobian / computeGeneralizedGravity / centerOfMass (tests/test_kinematics.py)
 * and the numpy formulas they replaced (tests/test_controller.py) to rounding. The kernels
 * do not check finiteness (the callers do) and let a NaN through (leg_torques' clip is
 * written with comparisons so that the simulator sees it and refuses it). The MPC's
 * kernels are in mpc/_native.c; the argument parsing both use is in native_common.h.
 */
#include "native_common.h"

/* model vector layout */
enum { M_GRAVITY = 0, M_BASE_MASS = 3, M_BASE_LEVER = 4, M_LEGS = 7 };
/* per joint: placement in the parent joint's frame (rotation row-major, translation),
 * axis index (0 x, 1 y, 2 z), mass and centre of mass (lever) of the body it moves */
enum { J_ROT = 0, J_TRANS = 9, J_AXIS = 12, J_MASS = 13, J_LEVER = 14, J_SIZE = 17 };
/* per leg: three joints, then the foot frame's translation in the last joint's frame */
enum { L_FOOT = 3 * J_SIZE, L_SIZE = 3 * J_SIZE + 3 };
#define MODEL_SIZE (M_LEGS + 4 * L_SIZE)

/* state vector layout (SimState.vector, exported as STATE_LAYOUT): base position 3,
 * quaternion 4 (x y z w), linear and angular velocity 3 + 3 (world), joint positions 12,
 * joint velocities 12 */
enum { S_POS = 0, S_QUAT = 3, S_LIN = 7, S_ANG = 10, S_Q = 13, S_DQ = 25, S_SIZE = 37 };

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

/* rotation matrix (row-major) of the quaternion x y z w as given: not normalised, as
 * pinocchio's Quaternion.toRotationMatrix */
static void quat_matrix(const double *quat, double *R) {
    double x = quat[0], y = quat[1], z = quat[2], w = quat[3];
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - z * w);     R[2] = 2 * (x * z + y * w);
    R[3] = 2 * (x * y + z * w);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - x * w);
    R[6] = 2 * (x * z - y * w);     R[7] = 2 * (y * z + x * w);     R[8] = 1 - 2 * (x * x + y * y);
}

/* R = Rp * rot(axis, angle): a revolute joint about one axis of its own frame */
static void joint_rotation(const double *Rp, int axis, double angle, double *R) {
    double c = cos(angle), s = sin(angle), J[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    int a = (axis + 1) % 3, b = (axis + 2) % 3;   /* the plane the joint rotates */
    J[3 * a + a] = c; J[3 * a + b] = -s;
    J[3 * b + a] = s; J[3 * b + b] = c;
    matmul(Rp, J, R);
}

/* ------------------------------------------------------------------------- kinematics */
static PyObject *kinematics(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"model", "state"};
    static const npy_intp sizes[] = {MODEL_SIZE, S_SIZE};
    static const int types[] = {NPY_DOUBLE, NPY_DOUBLE};
    PyArrayObject *in[2];
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "kinematics() takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    if (parse_arrays(args, in, types, sizes, names, 2) < 0) return NULL;
    const double *model = DATA(in[0]), *st = DATA(in[1]);
    const double *pb = st + S_POS, *vb = st + S_LIN, *wb = st + S_ANG, *q = st + S_Q, *dq = st + S_DQ;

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

    quat_matrix(st + S_QUAT, Rb);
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
    if (nargs != 12) {
        PyErr_Format(PyExc_TypeError, "leg_torques() takes 12 arguments (%zd given)", nargs);
        return NULL;
    }
    double kp = PyFloat_AsDouble(args[8]), kd = PyFloat_AsDouble(args[9]), lim = PyFloat_AsDouble(args[10]);
    double kd_stance = PyFloat_AsDouble(args[11]);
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
        /* stance legs take the MPC's force less a damping of the foot's velocity (a foot the
         * plan barely loads has no friction to hold it), swing legs a world-frame PD on the
         * swing reference */
        double f[3];
        for (int i = 0; i < 3; i++) {
            int e = 3 * leg + i;
            f[i] = stance[leg] ? fs[e] - kd_stance * fv[e] : kp * (pr[e] - fp[e]) + kd * (vr[e] - fv[e]);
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

/* ----------------------------------------------------------------------- simulator state */
/* state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,): PyBullet's
 * tuples (getBasePositionAndOrientation, getBaseVelocity, getJointStates: per joint
 * (q, dq, reaction, torque)) as one float array in the state layout (S_*) */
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
    npy_intp d[1] = {S_SIZE};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(1, d, NPY_DOUBLE);
    if (out == NULL) return NULL;
    double *v = PyArray_DATA(out);
    static const char *const names[] = {"base_pos", "base_quat", "lin_vel", "ang_vel"};
    static const Py_ssize_t starts[] = {S_POS, S_QUAT, S_LIN, S_ANG}, sizes[] = {3, 4, 3, 3};
    for (int i = 0; i < 4; i++) {
        if (floats_into(args[i], sizes[i], v + starts[i], names[i]) < 0) {
            Py_DECREF(out);
            return NULL;
        }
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
        v[S_Q + j] = PyFloat_AsDouble(PyTuple_GET_ITEM(js, 0));
        v[S_DQ + j] = PyFloat_AsDouble(PyTuple_GET_ITEM(js, 1));
    }
    Py_DECREF(joints);
    if (PyErr_Occurred()) {
        Py_DECREF(out);
        return NULL;
    }
    return (PyObject *)out;
}

/* ---------------------------------------------------------------------- quaternion */
static PyObject *quat_to_matrix(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"quat"};
    static const npy_intp sizes[] = {4};
    static const int types[] = {NPY_DOUBLE};
    PyArrayObject *in[1];
    if (nargs != 1) {
        PyErr_Format(PyExc_TypeError, "quat_to_matrix() takes 1 argument (%zd given)", nargs);
        return NULL;
    }
    if (parse_arrays(args, in, types, sizes, names, 1) < 0) return NULL;
    npy_intp d33[2] = {3, 3};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(2, d33, NPY_DOUBLE);
    if (out != NULL) quat_matrix(DATA(in[0]), PyArray_DATA(out));
    release(in, 1);
    return (PyObject *)out;
}

static PyMethodDef methods[] = {
    {"kinematics", (PyCFunction)(void (*)(void))kinematics, METH_FASTCALL,
     "kinematics(model, state (37,)) -> "
     "(foot_pos, foot_vel, leg_jacobians, gravity, com, rotation, base_pos)"},
    {"leg_torques", (PyCFunction)(void (*)(void))leg_torques, METH_FASTCALL,
     "leg_torques(foot_pos, foot_vel, leg_jacobians, gravity, pos_ref, vel_ref, stance_force, "
     "stance, kp, kd, limit) -> tau (12,)"},
    {"state_vector", (PyCFunction)(void (*)(void))state_vector, METH_FASTCALL,
     "state_vector(base_pos, base_quat, lin_vel, ang_vel, joint_states) -> (37,)"},
    {"quat_to_matrix", (PyCFunction)(void (*)(void))quat_to_matrix, METH_FASTCALL,
     "quat_to_matrix(quat (4,): x y z w, not normalised) -> rotation (3, 3)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "envs._native",
                                    "The robot's arithmetic of the control tick in C (kinematics, leg torques, simulator state, quaternion matrix).",
                                    -1, methods};

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    PyObject *layout = Py_BuildValue("((sii)(sii)(sii)(sii)(sii)(sii))", "base_pos", S_POS, S_QUAT - S_POS,
                                     "base_quat", S_QUAT, S_LIN - S_QUAT, "base_lin_vel", S_LIN, S_ANG - S_LIN,
                                     "base_ang_vel", S_ANG, S_Q - S_ANG, "q", S_Q, S_DQ - S_Q, "dq", S_DQ, S_SIZE - S_DQ);
    if (layout == NULL || PyModule_AddObject(m, "STATE_LAYOUT", layout) < 0) {
        Py_XDECREF(layout);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "MODEL_SIZE", MODEL_SIZE) < 0 || PyModule_AddIntConstant(m, "JOINT_SIZE", J_SIZE) < 0 ||
        PyModule_AddIntConstant(m, "LEG_SIZE", L_SIZE) < 0 || PyModule_AddIntConstant(m, "STATE_SIZE", S_SIZE) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
