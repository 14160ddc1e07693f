"""Solo-12 model files and constants shared by the simulator and the controllers.

The stock URDF is the one of the ``example-robot-data`` wheel (``docs/robot.md``); it is
never copied into the repository. :func:`lean_urdf_path` derives, at run time, a copy with
primitive collision shapes (sphere feet, boxes elsewhere) because the 17 convex-hull mesh
shapes of the stock model dominate PyBullet's step time.

Lean collision model (sizes measured from the STL bounding boxes at generation time):

* feet: sphere of radius :data:`FOOT_RADIUS` centred at the foot frame (the only shape meant
  to touch the ground);
* base, shoulders, upper legs: one box each, the axis-aligned bounding box of the mesh in
  the link frame (upper legs stop :data:`KNEE_RADIUS` below the knee axis: the mesh's
  round knee housing is deeper, and a box's corners that deep would touch first);
* lower legs: the mesh bounding box cut :data:`LOWER_LEG_CLEARANCE` above the foot centre,
  so that the shank cannot reach the ground before the foot sphere unless the shank is
  nearly horizontal.

Inertials and visuals are kept unchanged; every ``package://`` URI is rewritten to the
absolute ``share/`` folder because PyBullet only resolves ``package://`` for a URDF loaded
from where it was installed.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = [
    "ACTUATED_JOINTS",
    "FOOT_LINKS",
    "FOOT_NAMES",
    "FOOT_RADIUS",
    "KNEE_RADIUS",
    "LEG_NAMES",
    "LOWER_LEG_CLEARANCE",
    "STANDING_BASE_HEIGHT",
    "STANDING_Q",
    "TOTAL_MASS",
    "lean_urdf_path",
    "share_dir",
    "standing_base_height",
    "stock_urdf_path",
    "urdf_path",
]

#: PyBullet indices of the 12 revolute joints (HAA, HFE, KFE per leg; the ankles are fixed).
ACTUATED_JOINTS: list[int] = [0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14]
#: PyBullet link indices of the feet, order FL, FR, HL, HR.
FOOT_LINKS: list[int] = [3, 7, 11, 15]
#: Foot frame names (URDF links, pinocchio frames), order FL, FR, HL, HR.
FOOT_NAMES: tuple[str, str, str, str] = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
#: Leg prefixes, order FL, FR, HL, HR.
LEG_NAMES: tuple[str, str, str, str] = ("FL", "FR", "HL", "HR")
#: Foot sphere radius (m) of the lean model.
FOOT_RADIUS: float = 0.0171
#: Gap (m) between the foot centre and the bottom of the lean lower-leg box.
LOWER_LEG_CLEARANCE: float = 0.03
#: Knee housing reach (m) below the knee axis kept by the lean upper-leg box.
KNEE_RADIUS: float = 0.0135
#: SRDF "standing" pose: front legs [0, 0.8, -1.6], hind legs [0, -0.8, 1.6].
STANDING_Q: np.ndarray = np.array(
    [0.0, 0.8, -1.6, 0.0, 0.8, -1.6, 0.0, -0.8, 1.6, 0.0, -0.8, 1.6], dtype=float
)
STANDING_Q.setflags(write=False)  # shared constant: nobody should mutate it in place

# Bump when the generated URDF changes, so stale cached copies are not reused.
_LEAN_VERSION = "2"
_ERD_RELATIVE = Path("cmeel.prefix", "share", "example-robot-data")
_SOLO_RELATIVE = Path("robots", "solo_description", "robots", "solo12.urdf")


def share_dir() -> str:
    """Absolute ``share/`` folder of the cmeel prefix that ``package://`` URIs resolve against.

    :returns: e.g. ``<purelib>/cmeel.prefix/share``.
    :raises FileNotFoundError: if ``example-robot-data`` is not installed.
    """
    erd = Path(sysconfig.get_paths()["purelib"]) / _ERD_RELATIVE
    if not erd.is_dir():
        raise FileNotFoundError(
            f"example-robot-data not found at {erd}: install the 'example-robot-data' wheel "
            "(pip install -c constraints.txt example-robot-data)"
        )
    return str(erd.parent)


def stock_urdf_path() -> str:
    """Path of the stock Solo-12 URDF installed by the ``example-robot-data`` wheel.

    :returns: absolute path of ``solo12.urdf`` (mesh collision shapes, ``package://`` URIs).
    :raises FileNotFoundError: if the wheel or the file is missing.
    """
    path = Path(share_dir()) / "example-robot-data" / _SOLO_RELATIVE
    if not path.is_file():
        raise FileNotFoundError(
            f"Solo-12 URDF not found at {path}: the installed example-robot-data wheel does "
            "not ship robots/solo_description/robots/solo12.urdf"
        )
    return str(path)


def _stl_vertices(path: str) -> np.ndarray:
    """Read the vertices of an STL file (binary or ASCII) as an (N, 3) array.

    :param path: STL file.
    """
    data = Path(path).read_bytes()
    if len(data) >= 84:
        n_tri = struct.unpack_from("<I", data, 80)[0]
        if len(data) == 84 + 50 * n_tri:  # binary STL: the size identifies it reliably
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tri = np.frombuffer(data, dtype=rec, count=n_tri, offset=84)
            return tri["v"].reshape(-1, 3).astype(float)
    verts = [
        [float(x) for x in line.split()[1:4]]
        for line in data.decode("ascii", errors="replace").splitlines()
        if line.strip().startswith("vertex")
    ]
    return np.asarray(verts, dtype=float).reshape(-1, 3)


def _resolve_package_uri(uri: str, share: str) -> str:
    """Rewrite ``package://a/b`` to ``<share>/a/b`` (other URIs unchanged).

    :param uri: a mesh filename from the URDF.
    :param share: absolute ``share/`` folder.
    """
    if uri.startswith("package://"):
        return os.path.join(share, uri[len("package://"):])
    return uri


def _vec(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "0 0 0").split()], dtype=float)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _set_box(collision: ET.Element, lo: np.ndarray, hi: np.ndarray) -> None:
    """Replace a <collision>'s geometry by a box spanning [lo, hi] in the link frame."""
    _set_geometry(collision, 0.5 * (lo + hi), "box", {"size": _fmt(hi - lo)})


def _set_geometry(collision: ET.Element, xyz, kind: str, attrib: dict[str, str]) -> None:
    for child in list(collision):
        collision.remove(child)  # drop the mesh geometry, its origin and its (ignored) material
    ET.SubElement(collision, "origin", {"rpy": "0 0 0", "xyz": _fmt(xyz)})
    geometry = ET.SubElement(collision, "geometry")
    ET.SubElement(geometry, kind, attrib)


def _build_lean_urdf(stock: str, share: str) -> str:
    """Return the text of the lean URDF derived from the stock one.

    :param stock: stock URDF path.
    :param share: absolute ``share/`` folder for ``package://`` URIs.
    """
    tree = ET.parse(stock)
    robot = tree.getroot()
    # Foot origin in the lower-leg frame (fixed ankle joint), per leg.
    ankle_xyz = {
        j.find("parent").get("link"): _vec(j.find("origin").get("xyz"))
        for j in robot.iter("joint")
        if j.get("type") == "fixed" and j.get("name", "").endswith("_ANKLE")
    }
    # Knee (KFE) origin in the upper-leg frame, per leg.
    knee_xyz = {
        j.find("parent").get("link"): _vec(j.find("origin").get("xyz"))
        for j in robot.iter("joint")
        if j.get("name", "").endswith("_KFE")
    }
    for mesh in robot.iter("mesh"):
        mesh.set("filename", _resolve_package_uri(mesh.get("filename", ""), share))
    for link in robot.iter("link"):
        name = link.get("name", "")
        for collision in link.findall("collision"):
            if name.endswith("_FOOT"):
                _set_geometry(collision, (0.0, 0.0, 0.0), "sphere", {"radius": f"{FOOT_RADIUS}"})
                continue
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue  # already a primitive
            origin = collision.find("origin")
            offset = _vec(origin.get("xyz")) if origin is not None else np.zeros(3)
            if origin is not None and np.any(_vec(origin.get("rpy"))):
                raise ValueError(f"lean URDF: rotated collision origin on link {name} not handled")
            scale = _vec(mesh.get("scale")) if mesh.get("scale") else np.ones(3)
            verts = _stl_vertices(mesh.get("filename")) * scale + offset
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            if name.endswith("_LOWER_LEG") and name in ankle_xyz:
                # Cut the shank above the foot so that only the foot sphere touches.
                lo[2] = ankle_xyz[name][2] + LOWER_LEG_CLEARANCE
            if name.endswith("_UPPER_LEG") and name in knee_xyz:
                # The mesh's rounded knee housing reaches 2.2 cm below the knee axis; a box
                # that deep puts sharp corners under the foot when the knee folds, so stop
                # at the knee radius of the lower-leg box (which covers the joint).
                lo[2] = max(lo[2], knee_xyz[name][2] - KNEE_RADIUS)
            _set_box(collision, lo, hi)
    ET.indent(tree)
    header = (
        "<?xml version=\"1.0\" ?>\n"
        f"<!-- Generated by solostep.envs.robot_model (lean v{_LEAN_VERSION}) from {stock}. -->\n"
    )
    return header + ET.tostring(robot, encoding="unicode") + "\n"


@lru_cache(maxsize=None)
def lean_urdf_path() -> str:
    """Path of the lean Solo-12 URDF, generated on first use and cached in the temp dir.

    The cache key hashes the stock URDF, the share path (it is written into the file) and
    the generator version; the file is written atomically so concurrent workers are safe.

    :returns: ``<tempdir>/solostep-<hash>/solo12_lean.urdf``.
    :raises FileNotFoundError: if the stock model is missing.
    """
    stock = stock_urdf_path()
    share = share_dir()
    digest = hashlib.sha256()
    digest.update(Path(stock).read_bytes())
    digest.update(share.encode())
    digest.update(_LEAN_VERSION.encode())
    folder = Path(tempfile.gettempdir()) / f"solostep-{digest.hexdigest()[:16]}"
    target = folder / "solo12_lean.urdf"
    if target.is_file():
        return str(target)
    folder.mkdir(parents=True, exist_ok=True)
    text = _build_lean_urdf(stock, share)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".solo12_lean.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, target)  # atomic: readers never see a half-written file
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return str(target)


def urdf_path(collision: str = "lean") -> str:
    """URDF path for a collision model.

    :param collision: ``"lean"`` (primitives) or ``"mesh"`` (stock convex hulls).
    :raises ValueError: for another value.
    """
    if collision == "lean":
        return lean_urdf_path()
    if collision == "mesh":
        return stock_urdf_path()
    raise ValueError(f"collision must be one of {{'lean', 'mesh'}}, got {collision!r}")


def _urdf_total_mass(path: str) -> float:
    """Sum of the link masses of a URDF.

    :param path: URDF file.
    """
    root = ET.parse(path).getroot()
    return float(sum(float(m.get("value")) for m in root.iter("mass")))


def _leg_depth(q_leg) -> float:
    """Depth (m) of the foot frame below the base for one leg's joints, HAA = 0.

    Planar chain of this URDF (the KFE and ANKLE joints sit 0.16 m down their link, and
    with HAA at 0 the y offsets do not change the height): l1·cos(hfe) + l2·cos(hfe + kfe).

    :param q_leg: (3,) HAA, HFE, KFE.
    """
    l1, l2 = 0.16, 0.16
    hfe, kfe = float(q_leg[1]), float(q_leg[2])
    return l1 * math.cos(hfe) + l2 * math.cos(hfe + kfe)


@lru_cache(maxsize=None)
def _mesh_foot_radius() -> float:
    """Depth (m) of the stock foot mesh below the foot frame (its STL, ≈ 0.016)."""
    foot = Path(share_dir()) / "example-robot-data/robots/solo_description/meshes/stl/with_foot/solo_foot.stl"
    return float(-_stl_vertices(str(foot))[:, 2].min())


def standing_base_height(collision: str = "lean") -> float:
    """Base height (m) at which the feet just touch flat ground in :data:`STANDING_Q`.

    :param collision: ``"lean"`` (foot sphere, ≈ 0.2400 m) or ``"mesh"`` (foot mesh,
        ≈ 0.2389 m).
    :raises ValueError: for another collision model.
    """
    if collision == "lean":
        radius = FOOT_RADIUS
    elif collision == "mesh":
        radius = _mesh_foot_radius()
    else:
        raise ValueError(f"collision must be one of {{'lean', 'mesh'}}, got {collision!r}")
    return _leg_depth(STANDING_Q[:3]) + radius


#: Total mass (kg) of the robot, summed over the URDF's links (≈ 2.5 kg).
TOTAL_MASS: float = _urdf_total_mass(stock_urdf_path())
#: Base height (m) with the lean feet on the ground in the standing pose (≈ 0.2400).
STANDING_BASE_HEIGHT: float = standing_base_height("lean")
