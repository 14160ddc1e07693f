"""Kinematics of Solo-12 for the controllers: one compiled call per control step.

:meth:`Kinematics.update` takes the simulator's state (world-frame base velocities, as
PyBullet reports them) and fills foot positions/velocities, per-leg foot Jacobians, joint
gravity torques and the CoM. The robot's numbers (joint placements and axes, link masses
and centres of mass, foot frames, gravity) are read once from the pinocchio model of the
URDF into a flat vector (:func:`native_model`); each update is then one call of
``envs._native.kinematics`` (C), which runs the four serial legs of the free-floating base:

* foot positions by forward kinematics, leg Jacobians ``∂p_foot/∂q_leg = z_k × (p_foot − p_k)``
  (world-aligned, what pinocchio's ``getFrameJacobian(LOCAL_WORLD_ALIGNED)`` gives),
* foot velocities ``v_base + ω × (p_foot − p_base) + J_leg q̇_leg``,
* gravity torques ``g_k = −z_k · ((c_sub − p_k) × m_sub g)`` of the bodies below joint k
  (pinocchio's ``computeGeneralizedGravity``, joint rows),
* the CoM of all bodies.

Why not pinocchio per tick: its calls take ≈ 7 µs, but the Python around them (the foot
placements and Jacobians read through its wrappers, the numpy glue on 3×3 blocks) cost
≈ 20 µs a tick on a quiet machine, 12 % of an env step (``python -m benchmarks.profile_env``
before this change). The compiled call returns the same numbers to rounding; the tests
compare it with pinocchio on random states (``tests/test_kinematics.py``), and pinocchio
still places the frames that are read once (:meth:`_base_frame_positions`).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from envs import _native
from envs.robot_model import FOOT_NAMES, LEG_NAMES, STANDING_Q, stock_urdf_path
from envs.validation import check_vector

__all__ = ["Kinematics", "native_model", "quat_to_matrix", "rpy_from_quat", "rpy_from_quats", "yaw_from_quat"]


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


def quat_to_matrix(quat_xyzw) -> np.ndarray:
    """Rotation matrix of a quaternion x, y, z, w: the formula of the compiled kinematics
    (``envs._native.quat_to_matrix``, which takes the quaternion as given), on the
    normalised quaternion.

    :param quat_xyzw: (4,) finite, non-zero quaternion; normalised here.
    :raises ValueError: naming ``quat_xyzw`` if it is not four finite numbers or is zero.
    """
    quat = check_vector("quat_xyzw", quat_xyzw, (4,), "4 finite real numbers x, y, z, w")
    norm = np.linalg.norm(quat)
    if norm == 0.0:
        raise ValueError("quat_xyzw must be a non-zero quaternion, got (0, 0, 0, 0)")
    return _native.quat_to_matrix(quat / norm)


_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def native_model(model: "pin.Model", foot_frame_ids: list[int]) -> np.ndarray:
    """The flat float64 vector of ``envs._native.kinematics`` from a pinocchio model of
    Solo-12: gravity (3), base mass and CoM (1 + 3), then per leg three joints (placement
    rotation row-major 9, translation 3, axis index 1, mass 1, CoM 3) and the foot frame's
    translation in the knee's frame (3).

    :param model: a free-flyer pinocchio model whose joints 2–13 are four legs of three
        revolute joints about a frame axis (HAA, HFE, KFE), each the child of the previous
        (the first of the base), in the feet's order.
    :param foot_frame_ids: the four foot frames, each attached to its leg's last joint.
    :raises ValueError: if the model has another shape.
    """
    parts = [model.gravity.linear, [model.inertias[1].mass], model.inertias[1].lever]
    for leg, fid in enumerate(foot_frame_ids):
        joints = [2 + 3 * leg + k for k in range(3)]
        for k, jid in enumerate(joints):
            kind = model.joints[jid].shortname()
            parent = model.parents[jid]
            if kind not in _AXES or parent != (1 if k == 0 else joints[k - 1]):
                raise ValueError(f"joint {model.names[jid]} is {kind} with parent {parent}: "
                                 "expected four serial legs of revolute joints about frame axes")
            placement, inertia = model.jointPlacements[jid], model.inertias[jid]
            parts += [placement.rotation.reshape(9), placement.translation, [_AXES[kind]],
                      [inertia.mass], inertia.lever]
        frame = model.frames[fid]
        if frame.parentJoint != joints[-1]:
            raise ValueError(f"foot frame {frame.name} hangs from joint {frame.parentJoint}, "
                             f"expected {joints[-1]}")
        parts.append(frame.placement.translation)
    vector = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in parts])
    if vector.size != _native.MODEL_SIZE:
        raise ValueError(f"model vector has {vector.size} values, expected {_native.MODEL_SIZE}")
    vector.setflags(write=False)
    return vector


class Kinematics:
    """Foot kinematics, leg Jacobians, gravity torques and CoM of Solo-12 (one compiled call
    per update on the numbers of the pinocchio model, :func:`native_model`).

    :param urdf: URDF path; default the stock model (the lean one has the same kinematics
        and inertials, only collision shapes differ).

    After :meth:`update`, these attributes are valid (world frame, feet FL FR HL HR):

    * ``foot_pos`` (4, 3) foot frame positions,
    * ``foot_vel`` (4, 3) foot frame linear velocities,
    * ``leg_jacobians`` (4, 3, 3) ∂foot_pos/∂(leg's HAA, HFE, KFE), world-aligned,
    * ``gravity`` (12,) joint torques that balance gravity, g(q)[6:],
    * ``com`` (3,) centre of mass,
    * ``rotation`` (3, 3) base orientation, ``base_pos`` (3,).
    """

    def __init__(self, urdf: str | None = None) -> None:
        self.model = pin.buildModelFromUrdf(urdf or stock_urdf_path(), pin.JointModelFreeFlyer())
        if self.model.nq != 19 or self.model.nv != 18:
            raise ValueError(f"expected Solo-12 (nq 19, nv 18), got nq {self.model.nq}, nv {self.model.nv}")
        self.foot_frame_ids = [self.model.getFrameId(n) for n in FOOT_NAMES]
        if any(fid >= self.model.nframes for fid in self.foot_frame_ids):
            raise ValueError(f"URDF lacks one of the foot frames {FOOT_NAMES}")
        self.total_mass = float(pin.computeTotalMass(self.model))
        self._model_vector = native_model(self.model, self.foot_frame_ids)
        self.foot_pos = np.zeros((4, 3))
        self.foot_vel = np.zeros((4, 3))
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
        :raises ValueError: naming a part of the wrong size.
        """
        parts = []
        for name, value, size in (("base_pos", base_pos, 3), ("base_quat", base_quat_xyzw, 4),
                                  ("base_lin_vel", base_lin_vel_world, 3), ("base_ang_vel", base_ang_vel_world, 3),
                                  ("q", q, 12), ("dq", dq, 12)):
            arr = np.asarray(value, dtype=float).reshape(-1)
            if arr.size != size:
                raise ValueError(f"{name} must have {size} values, got {arr.size}")
            parts.append(arr)
        self.update_vector(np.concatenate(parts))

    def update_vector(self, state_vector: np.ndarray) -> None:
        """:meth:`update` from one (37,) array in :attr:`envs.sim.SimState.vector`'s layout
        (base position, quaternion, linear and angular velocity, joint positions and
        velocities): the controller's call every tick, one compiled call."""
        (self.foot_pos, self.foot_vel, self.leg_jacobians, self.gravity, self.com, self.rotation,
         self.base_pos) = _native.kinematics(self._model_vector, state_vector)

    def foot_pos_base(self) -> np.ndarray:
        """(4, 3) foot positions relative to the base, in the base frame (after update)."""
        return (self.foot_pos - self.base_pos) @ self.rotation

    def shoulder_positions_base(self) -> np.ndarray:
        """(4, 3) HAA joint positions in the base frame (constant: (±0.1946, ±0.0875, 0))."""
        return self._shoulders

    def standing_feet_base(self) -> np.ndarray:
        """(4, 3) foot positions in the base frame in ``STANDING_Q`` (≈ (±0.1946, ±0.147, −0.223))."""
        return self._standing_feet
