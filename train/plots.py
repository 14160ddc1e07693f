"""Plots of walking runs (matplotlib, headless Agg backend)."""

from __future__ import annotations

import numpy as np

FOOT_LABELS = ("FL", "FR", "HL", "HR")
FOOT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _period_means(t, signal, period):
    bins = np.floor(t / period).astype(int)
    counts = np.bincount(bins)
    ok = counts > 0
    centres = (np.arange(counts.size) + 0.5) * period
    means = np.stack([np.bincount(bins, weights=signal[:, j])[ok] / counts[ok] for j in range(signal.shape[1])], 1)
    return centres[ok], means


def planned_vs_landed(planned: list, landed: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Match each cycle's planned target of a swinging foot with that foot's next landing.

    :returns: ``time_before_touchdown (M,)``, ``error (M,)`` in m, ``foot (M,)``.
    """
    if not planned or not landed:
        return np.zeros(0), np.zeros(0), np.zeros(0, int)
    pt = np.array([p[0] for p in planned]); pf = np.array([p[1] for p in planned])
    pxy = np.array([p[2] for p in planned])
    lt = np.array([p[0] for p in landed]); lf = np.array([p[1] for p in landed])
    lxy = np.array([p[2] for p in landed])
    out_t, out_e, out_f = [], [], []
    for foot in range(4):
        mine = lf == foot
        if not np.any(mine):
            continue
        times, xy = lt[mine], lxy[mine]
        sel = pf == foot
        idx = np.searchsorted(times, pt[sel] + 1e-9)      # next landing after each plan
        valid = idx < times.size
        out_t.append(times[idx[valid]] - pt[sel][valid])
        out_e.append(np.linalg.norm(pxy[sel][valid] - xy[idx[valid]], axis=1))
        out_f.append(np.full(valid.sum(), foot))
    return np.concatenate(out_t), np.concatenate(out_e), np.concatenate(out_f)


def plot_walk(result, path: str) -> None:
    """Commanded vs actual velocities, a top view of footholds and base path, and how the
    planned footholds of successive cycles converge to the landed ones."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.summary
    period = 0.32
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax = axes[0, 0]
    names = ("vx (m/s)", "vy (m/s)", "wz (rad/s)")
    actual = np.column_stack([result.vel_h, result.wz])
    tc, means = _period_means(result.t, actual, period)
    for j, (name, color) in enumerate(zip(names, ("tab:blue", "tab:green", "tab:purple"))):
        ax.plot(result.t, actual[:, j], color=color, alpha=0.25, lw=0.6)
        ax.plot(tc, means[:, j], color=color, lw=1.8, label=f"{name} (period mean)")
        ax.plot(result.t, result.command[:, j], color=color, ls="--", lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_title(f"velocity tracking ({s['planner']}); dashed: command")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)

    ax = axes[0, 1]
    terrain = getattr(result, "terrain", None)
    if terrain is not None and not terrain.is_flat:
        terrain.draw(ax, zorder=-1)   # under the path and the footholds
    ax.plot(result.base_pos[:, 0], result.base_pos[:, 1], color="k", lw=1.2, label="base path")
    for foot in range(4):
        pts = np.array([p[2] for p in result.landed if p[1] == foot]).reshape(-1, 2)
        if pts.size:
            ax.scatter(pts[:, 0], pts[:, 1], s=10, color=FOOT_COLORS[foot], label=f"{FOOT_LABELS[foot]} landed")
    if terrain is not None and not terrain.is_flat:
        # The terrain spans the whole 8 m field: show the walked part of it.
        pts = np.concatenate([result.base_pos[:, :2].reshape(-1, 2)]
                             + [np.reshape(p[2], (1, 2)) for p in result.landed])
        lo, hi = pts.min(axis=0) - 0.4, pts.max(axis=0) + 0.4
        ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)"); ax.set_ylabel("y (m)")
    ax.set_title("top view: footholds and base path" + ("" if terrain is None or terrain.is_flat
                                                        else f" on {terrain.kind} (d = {terrain.difficulty:g})"))
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)

    ax = axes[1, 0]
    t_before, err, feet = planned_vs_landed(result.planned, result.landed)
    for foot in range(4):
        sel = feet == foot
        ax.scatter(t_before[sel], 1e3 * err[sel], s=6, alpha=0.4, color=FOOT_COLORS[foot], label=FOOT_LABELS[foot])
    if t_before.size:
        grid = np.unique(np.round(t_before, 3))
        med = [np.median(err[np.isclose(t_before, g, atol=5e-4)]) * 1e3 for g in grid]
        ax.plot(grid, med, color="k", lw=1.8, label="median")
    ax.invert_xaxis()
    ax.set_xlabel("time before touchdown (s)")
    ax.set_ylabel("|planned − landed| (mm)")
    ax.set_title("planned footholds of successive cycles vs the landed ones")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)

    ax = axes[1, 1]
    ax.axis("off")
    fmt = lambda v: "-" if v is None else (f"{v:.4f}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = [
        f"planner: {s['planner']}   gait: {s['gait']}   collision: {s['collision']}",
        f"command: {tuple(s['command'])}   friction: {s['friction']}",
        f"duration: {s['duration']} s   fell: {s['fell']} "
        f"{'' if not s['fell'] else '@ %.2f s (%s)' % (s['fall_time'], s['fall_cause'])}",
        f"vx_rmse: {fmt(s['vx_rmse'])}  vy_rmse: {fmt(s['vy_rmse'])}  wz_rmse: {fmt(s['wz_rmse'])}",
        f"MPC median: {fmt(s['mpc_solve_ms_median'])} ms   failures: {s['mpc_failures']}",
        f"real-time factor: {s['realtime_factor']:.2f}",
        f"pushes: {s['pushes']}",
    ]
    if s.get("terrain"):
        lines.append(f"terrain: {s['terrain']['kind']}  difficulty {s['terrain']['difficulty']:g}  "
                     f"seed {s['terrain']['seed']}")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
