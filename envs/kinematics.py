"""Pinocchio kinematics of Solo-12 for the controllers: one batched pass per control step.

:meth:`Kinematics.update` takes the simulator's state (world-frame base velocities, as
PyBullet reports them) and fills foot positions/velocities, per-leg foot Jacobians, joint
gravity torques and the CoM with five pinocchio calls:

1. ``computeJointJacobians`` (forward kinematics of the joints + all joint Jacobians),
2. ``updateFramePlacement`` × 4 (the foot frames only),
3. ``getFrameJacobian`` × 4 (LOCAL_WORLD_ALIGNED; the foot velocity is then ``J v``, no
   second kinematic pass with velocities; the base rotation is read off its angular block),
4. ``computeGeneralizedGravity``,
5. ``centerOfMass`` without its own kinematic pass (reuses the placements of step 1).

Measured here (2-core VM, pin 4.1.0, Python 3.11): the pinocchio calls themselves take
≈ 7 µs; the rest is Python glue, and reading ``data.oMf``/``data.oMi`` through their
wrappers (≈ 2.5 µs an element) cost more than the calls. Placing only the feet with
``updateFramePlacement`` (which returns the placement) and taking the base rotation from a
Jacobian cut the update by ≈ 30 % (old and new code alternated in one session: medians
127 → 90 µs on a loaded machine). ``python -m benchmarks.bench_sim`` prints the current figure.

Pinocchio's free-flyer velocity is expressed in the LOCAL base frame, so world base
velocities are rotated by Rᵀ first; its configuration quaternion is x, y, z, w like
PyBullet's.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from envs.robot_model import FOOT_NAMES, LEG_NAMES, STANDING_Q, stock_urdf_path

__all__ = ["Kinematics", "quat_to_matrix", "rpy_from_quat", "rpy_from_quats", "yaw_from_quat"]

_LEGS = np.arange(4)
# Flat indices into the (4, 3, 18) foot Jacobians of each leg's own joint columns
# 6+3i .. 8+3i (the block diagonal of (4, 3, 4, 3)): one take() instead of fancy indexing.
_LEG_BLOCKS = np.arange(4 * 3 * 18).reshape(4, 3, 18)[:, :, 6:].reshape(4, 3, 4, 3)[_LEGS, :, _LEGS, :]


def _yaw(x, y, z, w, atan2):
    return atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _rpy(x, y, z, w, atan2, asin_clipped):
    """The one ZYX roll/pitch/yaw formula of a quaternion x, y, z, w; the scalar helpers run
    it on Python floats with :mod:`math`, the vectorised one on arrays with numpy (whose
    SIMD arctan2/arcsin may differ from ``math`` in the last bit, so each keeps its own)."""
    roll = atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = asin_clipped(2 * (w * y - z * x))
    return roll, pitch, _yaw(x, y, z, w, atan2)


def _math_asin_clipped(s: float) -> float:
    return math.asin(max(-1.0, min(1.0, s)))


def _np_asin_clipped(s: np.ndarray) -> np.ndarray:
    return np.arcsin(np.clip(s, -1.0, 1.0))


def _floats(quat_xyzw):
    return quat_xyzw.tolist() if isinstance(quat_xyzw, np.ndarray) else quat_xyzw


def yaw_from_quat(quat_xyzw) -> float:
    """Yaw (ZYX) of a quaternion x, y, z, w, with Python floats (cheap per tick)."""
    return _yaw(*_floats(quat_xyzw), math.atan2)


def rpy_from_quat(quat_xyzw) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX) of a quaternion x, y, z, w, with Python floats."""
    return _rpy(*_floats(quat_xyzw), math.atan2, _math_asin_clipped)


def rpy_from_quats(quats_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw (ZYX) arrays of ``(T, 4)`` quaternions x, y, z, w (vectorised, for
    logs after a loop; :func:`envs.controller.quat_to_rpy` is its ``(3,)`` form)."""
    return _rpy(*np.asarray(quats_xyzw, dtype=float).T, np.arctan2, _np_asin_clipped)


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion x, y, z, w (plain numpy; not on the hot path).

    :param quat_xyzw: (4,) quaternion; normalised here.
    """
    x, y, z, w = np.asarray(quat_xyzw, dtype=float) / np.linalg.norm(quat_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class Kinematics:
    """Foot kinematics, leg Jacobians, gravity torques and CoM of Solo-12 (pinocchio).

    :param urdf: URDF path; default the stock model (the lean one has the same kinematics
        and inertials, only collision shapes differ).

    After :meth:`update`, these attributes are valid (world frame, feet FL FR HL HR):

    * ``foot_pos`` (4, 3) foot frame positions,
    * ``foot_vel`` (4, 3) foot frame linear velocities,
    * ``leg_jacobians`` (4, 3, 3) ∂foot_pos/∂(leg's HAA, HFE, KFE), world-aligned,
    * ``foot_jacobians`` (4, 3, 18) full translational Jacobians (columns: base linear and
      angular velocity in the base frame, then the 12 joints),
    * ``gravity`` (12,) joint torques that balance gravity, g(q)[6:],
    * ``com`` (3,) centre of mass,
    * ``rotation`` (3, 3) base orientation, ``base_pos`` (3,).
    """

    def __init__(self, urdf: str | None = None) -> None:
        self.model = pin.buildModelFromUrdf(urdf or stock_urdf_path(), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        if self.model.nq != 19 or self.model.nv != 18:
            raise ValueError(f"expected Solo-12 (nq 19, nv 18), got nq {self.model.nq}, nv {self.model.nv}")
        self.foot_frame_ids = [self.model.getFrameId(n) for n in FOOT_NAMES]
        if any(fid >= self.model.nframes for fid in self.foot_frame_ids):
            raise ValueError(f"URDF lacks one of the foot frames {FOOT_NAMES}")
        self.total_mass = float(pin.computeTotalMass(self.model))
        self._q = pin.neutral(self.model)
        self._v = np.zeros(self.model.nv)
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self.foot_pos = np.zeros((4, 3))
        self.foot_vel = np.zeros((4, 3))
        self.foot_jacobians = np.zeros((4, 3, 18))
        self.leg_jacobians = np.zeros((4, 3, 3))
        self.gravity = np.zeros(12)
        self.com = np.zeros(3)
        self.rotation = np.eye(3)
        self.base_pos = np.zeros(3)
        self._shoulders = self._base_frame_positions([f"{leg}_HAA" for leg in LEG_NAMES], np.zeros(12))
        self._standing_feet = self._base_frame_positions(list(FOOT_NAMES), np.asarray(STANDING_Q))

    def _base_frame_positions(self, names: list[str], q_joints: np.ndarray) -> np.ndarray:
        """Positions of named frames in the base frame for joint angles ``q_joints``."""
        q = pin.neutral(self.model)
        q[7:] = q_joints
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        out = np.array([data.oMf[self.model.getFrameId(n)].translation for n in names])
        out.setflags(write=False)
        return out

    def update(
        self,
        base_pos: np.ndarray,
        base_quat_xyzw: np.ndarray,
        q: np.ndarray,
        base_lin_vel_world: np.ndarray,
        base_ang_vel_world: np.ndarray,
        dq: np.ndarray,
    ) -> None:
        """Recompute every output attribute for one robot state.

        :param base_pos: (3,) world base position.
        :param base_quat_xyzw: (4,) base orientation x y z w (unit).
        :param q: (12,) joint positions.
        :param base_lin_vel_world: (3,) base linear velocity, world frame.
        :param base_ang_vel_world: (3,) base angular velocity, world frame.
        :param dq: (12,) joint velocities.
        """
        model, data, cfg, vel = self.model, self.data, self._q, self._v
        cfg[:3] = base_pos
        cfg[3:7] = base_quat_xyzw
        cfg[7:] = q
        pin.computeJointJacobians(model, data, cfg)  # also places every joint (oMi)
        # Only the four foot frames are placed (updateFramePlacement returns the placement:
        # cheaper than placing every frame and indexing data.oMf from Python).
        place, jac_fn, lwa, fids = pin.updateFramePlacement, pin.getFrameJacobian, self._lwa, self.foot_frame_ids
        pos = np.array([place(model, data, fid).translation for fid in fids])
        # Four feet (not joints); list + one np.array beats item assignment here.
        jac6 = np.array([jac_fn(model, data, fid, lwa) for fid in fids])
        # The free flyer's angular columns of a world-aligned Jacobian are the base rotation
        # R itself (R·I): no data.oMi[1] read, whose Python wrapper costs more than the rest.
        rot = jac6[0, 3:6, 3:6]
        # Free-flyer velocity is in the base frame: v_local = Rᵀ v_world (= v_worldᵀ R).
        vel[:3] = base_lin_vel_world @ rot
        vel[3:6] = base_ang_vel_world @ rot
        vel[6:] = dq
        jac = jac6[:, :3]
        self.leg_jacobians = jac.take(_LEG_BLOCKS)
        self.foot_jacobians = jac
        self.foot_pos = pos
        self.foot_vel = jac @ vel
        # centerOfMass without its own kinematic pass (reuses the placements above); it
        # must run before computeGeneralizedGravity, which rewrites the same buffers.
        self.com = pin.centerOfMass(model, data, pin.KinematicLevel.POSITION, False).copy()
        self.gravity = pin.computeGeneralizedGravity(model, data, cfg)[6:].copy()
        self.rotation = rot
        self.base_pos = cfg[:3].copy()

    def foot_pos_base(self) -> np.ndarray:
        """(4, 3) foot positions relative to the base, in the base frame (after update)."""
        return (self.foot_pos - self.base_pos) @ self.rotation

    def shoulder_positions_base(self) -> np.ndarray:
        """(4, 3) HAA joint positions in the base frame (constant: (±0.1946, ±0.0875, 0))."""
        return self._shoulders

    def standing_feet_base(self) -> np.ndarray:
        """(4, 3) foot positions in the base frame in ``STANDING_Q`` (≈ (±0.1946, ±0.147, −0.223))."""
        return self._standing_feet
