"""Rendering of ``Solo12Footstep-v0``: the camera following the base, and the foothold
markers (controller targets and the next decision's nominal footholds) drawn into the
``"rgb_array"`` image or as GUI debug points in ``"human"`` mode."""

from __future__ import annotations

import time

import numpy as np
import pybullet as p

__all__ = ["CAMERA", "FOOT_COLOURS", "HumanView", "camera_matrices", "render_rgb"]

#: Camera of ``render()`` (``Solo12Sim.render`` arguments), following the base.
CAMERA = {"width": 320, "height": 240, "distance": 1.0, "yaw": 45.0, "pitch": -25.0, "fov": 60.0}
#: Marker colours per foot FL, FR, HL, HR (RGB).
FOOT_COLOURS = np.array([[230, 30, 30], [30, 200, 30], [30, 90, 240], [240, 200, 20]], dtype=np.uint8)
#: Half-width of a marker square (pixels).
_MARKER_RADIUS = 3


def camera_matrices(target) -> tuple[np.ndarray, np.ndarray]:
    """View and projection matrices (4×4, row-major) of :data:`CAMERA` looking at ``target``."""
    cam = CAMERA
    view = p.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=list(map(float, target)), distance=cam["distance"], yaw=cam["yaw"],
        pitch=cam["pitch"], roll=0.0, upAxisIndex=2)
    proj = p.computeProjectionMatrixFOV(fov=cam["fov"], aspect=cam["width"] / cam["height"],
                                        nearVal=0.01, farVal=20.0)
    # PyBullet returns column-major 4×4 matrices.
    return np.array(view).reshape(4, 4).T, np.array(proj).reshape(4, 4).T


def render_rgb(sim, target, targets, nominal) -> np.ndarray:
    """(H, W, 3) uint8 image of ``sim`` from :data:`CAMERA` looking at ``target``, with the
    landing ``targets`` (4, 2) as filled squares and the ``nominal`` footholds (4, 2) as
    outlined squares in :data:`FOOT_COLOURS` (not occluded)."""
    cam = CAMERA
    img = sim.render(width=cam["width"], height=cam["height"], target=target,
                     distance=cam["distance"], yaw=cam["yaw"], pitch=cam["pitch"], fov=cam["fov"])
    V, P = camera_matrices(target)
    W, H = cam["width"], cam["height"]

    def project(xy):
        pts = np.column_stack([xy, np.zeros(len(xy)), np.ones(len(xy))])
        clip = pts @ (P @ V).T
        ok = clip[:, 3] > 1e-6
        ndc = clip[:, :3] / np.where(ok, clip[:, 3], 1.0)[:, None]
        u = ((ndc[:, 0] + 1.0) * 0.5 * W).round().astype(int)
        v = ((1.0 - ndc[:, 1]) * 0.5 * H).round().astype(int)
        return u, v, ok

    for xy, filled in ((np.asarray(targets), True), (nominal, False)):
        u, v, ok = project(xy)
        for i in range(4):
            if not ok[i]:
                continue
            r = _MARKER_RADIUS
            u0, u1 = max(u[i] - r, 0), min(u[i] + r + 1, W)
            v0, v1 = max(v[i] - r, 0), min(v[i] + r + 1, H)
            if u0 >= u1 or v0 >= v1:
                continue
            if filled:
                img[v0:v1, u0:u1] = FOOT_COLOURS[i]
            else:
                img[v0:v1, u0] = img[v0:v1, u1 - 1] = FOOT_COLOURS[i]
                img[v0, u0:u1] = img[v1 - 1, u0:u1] = FOOT_COLOURS[i]
    return img


class HumanView:
    """The PyBullet GUI of ``render_mode="human"``: camera, foothold markers, real-time pace."""

    def __init__(self) -> None:
        self.marker_id: int | None = None   # debug-points item replaced at each update
        self._wall0: float | None = None

    def forget_markers(self) -> None:
        """The simulator was rebuilt: its debug items are gone."""
        self.marker_id = None

    def update(self, sim, base_pos, targets, nominal, tick: int, dt: float) -> None:
        """Follow ``base_pos``, draw ``targets`` (4, 2) and ``nominal`` (4, 2) (half
        brightness), then sleep so that simulated time ``tick·dt`` runs no faster than real time."""
        cid = sim.client
        cam = CAMERA
        try:
            p.resetDebugVisualizerCamera(cam["distance"], cam["yaw"], cam["pitch"],
                                         list(map(float, base_pos)), physicsClientId=cid)
            pts = [[float(x), float(y), 0.002] for x, y in np.asarray(targets)]
            pts += [[float(x), float(y), 0.002] for x, y in nominal]
            colours = (np.vstack([FOOT_COLOURS, FOOT_COLOURS // 2]) / 255.0).tolist()
            kwargs = {"pointSize": 8, "physicsClientId": cid}
            if self.marker_id is not None:
                kwargs["replaceItemUniqueId"] = self.marker_id
            uid = p.addUserDebugPoints(pts, colours, **kwargs)
            self.marker_id = uid if uid >= 0 else None
        except Exception:  # GUI closed by the user, or an old PyBullet: rendering is optional
            pass
        # Run no faster than real time, so the GUI shows the motion as it is simulated.
        now = time.perf_counter()
        if self._wall0 is None or tick == 0:
            self._wall0 = now - tick * dt
        lag = tick * dt - (now - self._wall0)
        if lag > 0:
            time.sleep(min(lag, 1.0))
