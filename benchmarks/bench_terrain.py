"""Physics speed on terrain against flat ground: ``python -m benchmarks.bench_terrain [--rounds N] [--json PATH]``.

Bare ``stepSimulation`` real-time factor (:func:`benchmarks.bench_sim.bare_stepping_rtf`:
Solo-12 standing still, pose held by PyBullet's position motors, 1 kHz) of the stock mesh
URDF and of the lean model, on the flat infinite plane, on ``stones`` d = 0.5 and on
``gaps`` d = 0.5 (the robot on its start platform, the terrain's triangle-mesh body as the
ground). The cases alternate within each round (15 rounds of 0.4 s by default: short runs,
so slow phases of a busy machine hit all of them alike); every figure is the median over the rounds, and each ratio is terrain / flat of the
same robot in the same run (goal ≥ 0.8). The mesh URDF is also timed on pybullet_data's
``plane.urdf`` (``flat_stock``, the project's throughput baseline): on any ground but the
infinite plane its convex-hull feet pay for general contacts, and that ratio shows the
terrain against the same kind of contact.

``--representations`` adds the two collision representations the triangle mesh was chosen
over, for the same stones: a PyBullet heightfield (``--heightfield-cell`` grid, its pit
edges are one-cell ramps) and one multi-link body of boxes (PyBullet keeps only the first
16 children of a compound shape, so 16 boxes per link); with their build times.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pybullet as p

from benchmarks.bench_sim import hold_with_position_motors, bare_stepping_rtf
from benchmarks.common import bench_parser, write_json
from envs.sim import Solo12Sim
from envs.terrain import FIELD_X, FIELD_Y, Terrain, make_terrain

__all__ = ["run", "terrain_cases"]

#: Difficulty and seed of the benchmarked terrains.
DIFFICULTY = 0.5
SEED = 0
#: Children PyBullet keeps in one compound collision shape (measured: the rest are dropped).
_MAX_COMPOUND = 16


def terrain_cases() -> dict[str, Terrain]:
    """The benchmarked grounds: ``flat``, ``stones`` and ``gaps`` at d = 0.5, seed 0."""
    return {kind: make_terrain(kind, 0.0 if kind == "flat" else DIFFICULTY, SEED)
            for kind in ("flat", "stones", "gaps")}


# ------------------------------------------------------------------ alternative bodies
def _heightfield_body(terrain: Terrain, client: int, cell: float) -> int:
    x = np.arange(FIELD_X[0] - 0.5, FIELD_X[1] + 0.5 + cell / 2, cell)
    y = np.arange(FIELD_Y[0] - 0.5, FIELD_Y[1] + 0.5 + cell / 2, cell)
    gx, gy = np.meshgrid(x, y)  # rows along y: PyBullet's row-major heightfield layout
    heights = terrain.height_at(np.stack([gx, gy], axis=-1))
    shape = p.createCollisionShape(p.GEOM_HEIGHTFIELD, meshScale=[cell, cell, 1.0],
                                   heightfieldData=heights.ravel().tolist(), numHeightfieldRows=len(x),
                                   numHeightfieldColumns=len(y), physicsClientId=client)
    # Bullet centres a heightfield on its bounding box: shift it back to the world grid.
    centre = [(x[0] + x[-1]) / 2, (y[0] + y[-1]) / 2, -terrain.pit_depth / 2]
    return p.createMultiBody(0.0, shape, basePosition=centre, physicsClientId=client)


def _boxes_body(terrain: Terrain, client: int) -> int:
    r = terrain.rectangles
    depth = terrain.pit_depth
    half = np.c_[(r[:, 2:] - r[:, :2]) / 2, np.full(len(r), depth / 2)]
    centre = np.c_[(r[:, :2] + r[:, 2:]) / 2, np.full(len(r), -depth / 2)]
    links = [p.createCollisionShapeArray([p.GEOM_BOX] * len(h), halfExtents=h.tolist(),
                                         collisionFramePositions=c.tolist(), physicsClientId=client)
             for h, c in zip(np.array_split(half, -(-len(r) // _MAX_COMPOUND)),
                             np.array_split(centre, -(-len(r) // _MAX_COMPOUND)))]
    floor = p.createCollisionShape(p.GEOM_BOX, halfExtents=[50.0, 50.0, 0.05], physicsClientId=client)
    n = len(links)
    return p.createMultiBody(
        0.0, floor, basePosition=[0.0, 0.0, -depth - 0.05], linkMasses=[0.0] * n,
        linkCollisionShapeIndices=links, linkVisualShapeIndices=[-1] * n,
        linkPositions=[[0.0, 0.0, depth + 0.05]] * n, linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
        linkInertialFramePositions=[[0.0, 0.0, 0.0]] * n, linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
        linkParentIndices=[0] * n, linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0.0, 0.0, 1.0]] * n,
        physicsClientId=client)


def _alternative_rtf(build, collision: str, seconds: float) -> tuple[float, float]:
    """(real-time factor, build seconds) of the standing robot on the body ``build(client)``
    makes in place of the plane (bare stepping, as :func:`bare_stepping_rtf`)."""
    with Solo12Sim(collision=collision) as sim:
        cid = sim.client
        p.removeBody(sim.plane, physicsClientId=cid)
        t0 = time.perf_counter()
        build(cid)
        built = time.perf_counter() - t0
        sim.reset()
        hold_with_position_motors(sim)
        for _ in range(200):
            p.stepSimulation(physicsClientId=cid)
        n = max(1, int(round(seconds / sim.dt)))
        t0 = time.perf_counter()
        for _ in range(n):
            p.stepSimulation(physicsClientId=cid)
        return n * sim.dt / (time.perf_counter() - t0), built


def _mesh_build_seconds(terrain: Terrain) -> float:
    cid = p.connect(p.DIRECT)
    try:
        t0 = time.perf_counter()
        terrain.build(cid)
        return time.perf_counter() - t0
    finally:
        p.disconnect(physicsClientId=cid)


# ------------------------------------------------------------------ the benchmark
def run(rounds: int = 15, seconds: float = 0.4, collisions=("mesh", "lean"), representations: bool = False,
        heightfield_cell: float = 0.01) -> dict:
    """All figures of this benchmark.

    :param rounds: alternating rounds (medians over them are reported).
    :param seconds: simulated seconds per timed run.
    :param collisions: robot collision models to time (``"mesh"`` is the stock URDF).
    :param representations: also time the heightfield and box-body alternatives (stones).
    :param heightfield_cell: heightfield grid step (m).
    :returns: name → value (real-time factors, ratios to flat, build times in ms).
    """
    if rounds < 1 or seconds <= 0:
        raise ValueError(f"rounds must be >= 1 and seconds > 0, got {rounds}, {seconds}")
    cases = terrain_cases()
    samples: dict[str, list[float]] = {}
    stones = cases["stones"]
    for _ in range(rounds):
        for collision in collisions:
            for kind, terrain in cases.items():
                samples.setdefault(f"rtf_{collision}_{kind}", []).append(
                    bare_stepping_rtf(collision, seconds, 1, ground="plane", terrain=terrain))
                if kind == "flat" and collision == "mesh":
                    samples.setdefault("rtf_mesh_flat_stock", []).append(
                        bare_stepping_rtf("mesh", seconds, 1, ground="stock"))
            if representations:
                for name, build in (("heightfield", lambda c: _heightfield_body(stones, c, heightfield_cell)),
                                    ("boxes", lambda c: _boxes_body(stones, c))):
                    rtf, built = _alternative_rtf(build, collision, seconds)
                    samples.setdefault(f"rtf_{collision}_stones_{name}", []).append(rtf)
                    samples.setdefault(f"build_ms_stones_{name}", []).append(built * 1e3)
        for kind in ("stones", "gaps"):
            samples.setdefault(f"build_ms_{kind}", []).append(_mesh_build_seconds(cases[kind]) * 1e3)
    res: dict = {k: float(statistics.median(v)) for k, v in samples.items()}
    for collision in collisions:
        flat = res[f"rtf_{collision}_flat"]
        for key in [k for k in res if k.startswith(f"rtf_{collision}_") and k != f"rtf_{collision}_flat"]:
            res["ratio_" + key[4:] + "_over_flat"] = res[key] / flat
            if collision == "mesh" and "flat" not in key:
                res["ratio_" + key[4:] + "_over_flat_stock"] = res[key] / res["rtf_mesh_flat_stock"]
    res["rounds"] = rounds
    res["seconds"] = seconds
    res["regions"] = {kind: len(t) for kind, t in cases.items()}
    return res


def _print_table(res: dict) -> None:
    rows = []
    for key, value in res.items():
        if key.startswith("rtf_"):
            ratio = res.get("ratio_" + key[4:] + "_over_flat")
            stock = res.get("ratio_" + key[4:] + "_over_flat_stock")
            rows.append((f"bare stepSimulation RTF, {key[4:].replace('_', ' ')}", f"{value:.2f}x",
                         f"{1e3 / value:.1f} µs/step" + (f", {ratio:.2f} of flat" if ratio else "")
                         + (f", {stock:.2f} of flat stock" if stock else "")))
        elif key.startswith("build_ms_"):
            rows.append((f"build, {key[9:].replace('_', ' ')}", f"{value:.1f} ms", ""))
    width = max(len(r[0]) for r in rows)
    print(f"{'measure (medians of ' + str(res['rounds']) + ' alternating rounds)':<{width}}  {'value':>10}  note")
    print("-" * (width + 40))
    for name, value, note in rows:
        print(f"{name:<{width}}  {value:>10}  {note}")
    print(f"regions: {res['regions']}")


def main(argv: list[str] | None = None) -> dict:
    """Command-line entry point.

    :param argv: arguments (default ``sys.argv[1:]``).
    """
    parser = bench_parser(__doc__)
    parser.add_argument("--rounds", type=int, default=15, help="alternating rounds (median)")
    parser.add_argument("--seconds", type=float, default=0.4, help="simulated s per timed run")
    parser.add_argument("--collision", nargs="+", default=["mesh", "lean"], choices=["mesh", "lean"],
                        help="robot collision models to time")
    parser.add_argument("--representations", action="store_true",
                        help="also time a heightfield and a box body for the same stones")
    parser.add_argument("--heightfield-cell", type=float, default=0.01, help="heightfield grid step (m)")
    args = parser.parse_args(argv)
    res = run(rounds=args.rounds, seconds=args.seconds, collisions=tuple(args.collision),
              representations=args.representations, heightfield_cell=args.heightfield_cell)
    _print_table(res)
    return write_json(res, args.json)


if __name__ == "__main__":
    main()
