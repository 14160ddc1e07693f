"""Simulator and kinematics speed: ``python -m benchmarks.bench_sim [--repeats N] [--json PATH]``.

Measures, in one run so the numbers are comparable (machines vary):

* bare ``stepSimulation`` speed, in simulated seconds per wall second (real-time factor),
  of the stock mesh model and of the lean model, standing still, held by PyBullet's own
  POSITION_CONTROL motors (no Python in the loop), and their ratio;
* the same physics-only figure while a torque-controlled joint PD holds the pose (how the
  controllers run): the motors' constraint solve dominates the first figure and hides
  most of the collision-shape cost;
* µs per :meth:`Kinematics.update`, per :meth:`Solo12Sim.state` and per
  :meth:`Solo12Sim.step` (lean and mesh; the step under the standing joint PD).

Every figure is the median over ``repeats`` runs. Other benchmarks import
:func:`bare_stepping_rtf` as their physics-only baseline.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pybullet as p

from benchmarks.common import bench_parser, write_json
from envs.kinematics import Kinematics
from envs.robot_model import ACTUATED_JOINTS, STANDING_Q
from envs.sim import Solo12Sim

__all__ = [
    "BASELINES",
    "bare_baselines",
    "bare_stepping_rtf",
    "hold_with_position_motors",
    "kinematics_update_us",
    "pd_physics_rtf",
    "run",
    "sim_state_us",
    "sim_step_us",
]


def hold_with_position_motors(sim: Solo12Sim) -> None:
    """Hold STANDING_Q with PyBullet's joint motors (force-limited like the real 2.7 N·m)."""
    p.setJointMotorControlArray(
        sim.robot,
        ACTUATED_JOINTS,
        p.POSITION_CONTROL,
        targetPositions=list(STANDING_Q),
        forces=[sim.torque_limit] * 12,
        physicsClientId=sim.client,
    )


def standing_pd_torque(st) -> np.ndarray:
    """The standing joint PD of ``docs/robot.md`` (Kp 5, Kd 0.25, clipped at ±3 N·m)."""
    return np.clip(5.0 * (STANDING_Q - st.q) - 0.25 * st.dq, -3.0, 3.0)


def bare_stepping_rtf(collision: str = "mesh", seconds: float = 2.0, repeats: int = 3,
                      ground: str = "stock", terrain=None) -> float:
    """Real-time factor of bare ``stepSimulation`` for Solo-12 standing still at 1 kHz.

    The throughput baseline of the issues is ``collision="mesh", ground="stock"``: the stock
    URDF on pybullet_data's ``plane.urdf``, as PyBullet loads them (≈ 5–6× real time here,
    the figure of ``docs/robot.md``). ``ground="plane"`` (this package's cheaper infinite plane)
    gives the same robot a faster, harsher baseline (≈ 8×); benchmarks print both.

    :param collision: ``"mesh"`` (stock URDF, the usual baseline) or ``"lean"``.
    :param seconds: simulated seconds per repeat.
    :param repeats: number of timed repeats (a fresh settle each time).
    :param ground: ``"stock"`` (``plane.urdf``) or ``"plane"`` (see :class:`Solo12Sim`).
    :param terrain: an :class:`~envs.terrain.Terrain` the robot stands on (its start
        platform), ``None`` for flat ground; a non-flat one needs ``ground="plane"``.
    :returns: median simulated seconds per wall-clock second.
    """
    if seconds <= 0 or repeats < 1:
        raise ValueError(f"seconds must be > 0 and repeats >= 1, got {seconds}, {repeats}")
    rtfs = []
    with Solo12Sim(collision=collision, ground=ground, terrain=terrain) as sim:
        cid = sim.client
        n = max(1, int(round(seconds / sim.dt)))
        for _ in range(repeats):
            sim.reset()
            hold_with_position_motors(sim)
            for _ in range(200):  # settle onto the feet so contacts are steady when timed
                p.stepSimulation(physicsClientId=cid)
            t0 = time.perf_counter()
            for _ in range(n):
                p.stepSimulation(physicsClientId=cid)
            rtfs.append(n * sim.dt / (time.perf_counter() - t0))
    return float(statistics.median(rtfs))


#: The two throughput baselines (``ground`` of :func:`bare_stepping_rtf`) and their labels.
BASELINES = {"stock": "stock URDF on plane.urdf", "plane": "stock URDF on the infinite plane"}


def bare_baselines(seconds: float = 2.0, repeats: int = 3) -> dict[str, float]:
    """One round of both baselines: :func:`bare_stepping_rtf` of the stock mesh URDF on each
    ground of :data:`BASELINES` (benchmarks alternate rounds of it with what they time)."""
    return {g: bare_stepping_rtf("mesh", seconds, repeats, ground=g) for g in BASELINES}


def pd_physics_rtf(collision: str = "mesh", seconds: float = 2.0, repeats: int = 3) -> float:
    """Real-time factor of ``stepSimulation`` alone while the spec's joint PD holds the pose
    through TORQUE_CONTROL (the way the controllers drive the robot).

    PyBullet's POSITION_CONTROL motors add constraint rows whose solve (~100 µs a step
    here) dominates and hides the collision-shape cost; under torque control the physics
    step is mostly collision detection and contact solving, where the lean model pays off.

    :param collision: ``"mesh"`` or ``"lean"``.
    :param seconds: simulated seconds per repeat.
    :param repeats: timed repeats.
    :returns: median simulated seconds per wall second of ``stepSimulation`` time only.
    """
    with Solo12Sim(collision=collision) as sim:
        cid, robot = sim.client, sim.robot

        def apply(tau):
            p.setJointMotorControlArray(robot, ACTUATED_JOINTS, p.TORQUE_CONTROL, forces=tau.tolist(),
                                        physicsClientId=cid)

        n, totals = standing_step_seconds(sim, seconds, repeats, apply,
                                          lambda tau: p.stepSimulation(physicsClientId=cid))
        return float(statistics.median([n * sim.dt / total for total in totals]))


def standing_step_seconds(sim: Solo12Sim, seconds: float, repeats: int, apply, timed) -> tuple[int, list]:
    """``repeats`` runs of ``n = seconds / sim.dt`` ticks from ``sim.reset()`` under the standing
    joint PD: each tick ``apply(tau)`` untimed, then ``timed(tau)`` timed. Returns ``n`` and the
    timed seconds of each run."""
    n = max(1, int(round(seconds / sim.dt)))
    totals = []
    for _ in range(repeats):
        sim.reset()
        total = 0.0
        for _ in range(n):
            tau = standing_pd_torque(sim.state())
            apply(tau)
            t0 = time.perf_counter()
            timed(tau)
            total += time.perf_counter() - t0
        totals.append(total)
    return n, totals


def kinematics_update_us(calls: int = 20000, repeats: int = 3) -> float:
    """Median µs per :meth:`Kinematics.update` on a fixed non-trivial state.

    :param calls: calls per repeat.
    :param repeats: timed repeats.
    """
    kin = Kinematics()
    rng = np.random.default_rng(0)
    quat = rng.normal(size=4)
    args = (
        np.array([0.1, -0.2, 0.24]),
        quat / np.linalg.norm(quat),
        np.asarray(STANDING_Q) + rng.normal(scale=0.1, size=12),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=12),
    )
    for _ in range(1000):  # warm-up
        kin.update(*args)
    return median_us_per_call(lambda: kin.update(*args), calls, repeats)


def sim_state_us(calls: int = 20000, repeats: int = 3) -> float:
    """Median µs per :meth:`Solo12Sim.state` (lean model, standing).

    :param calls: calls per repeat.
    :param repeats: timed repeats.
    """
    with Solo12Sim() as sim:
        return median_us_per_call(sim.state, calls, repeats)


def median_us_per_call(fn, calls: int, repeats: int) -> float:
    """Median over ``repeats`` of the µs per call of ``calls`` back-to-back ``fn()`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls * 1e6)
    return float(statistics.median(times))


def sim_step_us(collision: str = "lean", seconds: float = 2.0, repeats: int = 3) -> float:
    """Median µs per :meth:`Solo12Sim.step` standing under the spec's joint PD.

    Only the ``step`` call is timed (the PD and ``state`` run outside the timer).

    :param collision: ``"lean"`` or ``"mesh"``.
    :param seconds: simulated seconds per repeat.
    :param repeats: timed repeats.
    """
    with Solo12Sim(collision=collision) as sim:
        n, totals = standing_step_seconds(sim, seconds, repeats, lambda tau: None, sim.step)
    return float(statistics.median([total / n * 1e6 for total in totals]))


def run(repeats: int = 3, seconds: float = 2.0) -> dict[str, float]:
    """All figures of this benchmark.

    :param repeats: repeats per figure (medians are reported).
    :param seconds: simulated seconds per stepping repeat.
    :returns: name → value.
    """
    stock = bare_stepping_rtf("mesh", seconds, repeats, ground="stock")
    mesh = bare_stepping_rtf("mesh", seconds, repeats, ground="plane")
    lean = bare_stepping_rtf("lean", seconds, repeats, ground="plane")
    pd_mesh = pd_physics_rtf("mesh", seconds, repeats)
    pd_lean = pd_physics_rtf("lean", seconds, repeats)
    step_lean = sim_step_us("lean", seconds, repeats)
    step_mesh = sim_step_us("mesh", seconds, repeats)
    return {
        "bare_rtf_stock": stock,
        "bare_rtf_mesh": mesh,
        "bare_rtf_lean": lean,
        "bare_rtf_ratio_lean_over_mesh": lean / mesh,
        "pd_physics_rtf_mesh": pd_mesh,
        "pd_physics_rtf_lean": pd_lean,
        "pd_physics_rtf_ratio_lean_over_mesh": pd_lean / pd_mesh,
        "sim_step_us_lean": step_lean,
        "sim_step_us_mesh": step_mesh,
        # Python cost of step() beyond the physics it triggers (clip, checks, one write).
        "sim_step_overhead_us_lean": step_lean - 1e3 / pd_lean,  # dt = 1 ms
        "sim_state_us": sim_state_us(repeats=repeats),
        "kinematics_update_us": kinematics_update_us(repeats=repeats),
    }


def _print_table(res: dict[str, float]) -> None:
    def us(rtf: float) -> str:
        return f"{1e3 / rtf:.1f} µs/step"  # 1 ms physics step

    rows = [
        ("bare stepSimulation RTF, stock URDF on plane.urdf (motors hold)", f"{res['bare_rtf_stock']:.1f}x", us(res["bare_rtf_stock"])),
        ("bare stepSimulation RTF, mesh URDF on the infinite plane", f"{res['bare_rtf_mesh']:.1f}x", us(res["bare_rtf_mesh"])),
        ("bare stepSimulation RTF, lean URDF on the infinite plane", f"{res['bare_rtf_lean']:.1f}x", us(res["bare_rtf_lean"])),
        ("  ratio lean / mesh", f"{res['bare_rtf_ratio_lean_over_mesh']:.2f}", ""),
        ("stepSimulation RTF, mesh (torque PD hold)", f"{res['pd_physics_rtf_mesh']:.1f}x", us(res["pd_physics_rtf_mesh"])),
        ("stepSimulation RTF, lean (torque PD hold)", f"{res['pd_physics_rtf_lean']:.1f}x", us(res["pd_physics_rtf_lean"])),
        ("  ratio lean / mesh", f"{res['pd_physics_rtf_ratio_lean_over_mesh']:.2f}", ""),
        ("Solo12Sim.step, lean", f"{res['sim_step_us_lean']:.1f} µs", f"{res['sim_step_overhead_us_lean']:+.1f} µs over its physics"),
        ("Solo12Sim.step, mesh", f"{res['sim_step_us_mesh']:.1f} µs", ""),
        ("Solo12Sim.state", f"{res['sim_state_us']:.1f} µs", ""),
        ("Kinematics.update", f"{res['kinematics_update_us']:.1f} µs", ""),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"{'measure (medians)':<{width}}  {'value':>10}  note")
    print("-" * (width + 32))
    for name, value, note in rows:
        print(f"{name:<{width}}  {value:>10}  {note}")


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Command-line entry point.

    :param argv: arguments (default ``sys.argv[1:]``).
    """
    parser = bench_parser(__doc__)
    parser.add_argument("--repeats", type=int, default=3, help="repeats per figure (median)")
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated s per stepping repeat")
    args = parser.parse_args(argv)
    res = run(repeats=args.repeats, seconds=args.seconds)
    _print_table(res)
    return write_json(res, args.json)


if __name__ == "__main__":
    main()
