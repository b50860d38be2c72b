"""``planner replay --plot``: the site map of a logged flight (the paper's Figures 3 and 4 for any log).

The plume field where the mission has a ``[simulation]`` block, every vehicle's track (the positions
it reported, generation by generation), the territories and the declared vs. true sources.
matplotlib is optional (``pip install 'odour-planner[plots]'``); without it the command says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.log.reader import LogContents
from planner.log.replay import logged_mission
from planner.log.writer import LogError
from planner.world.build import mean_plume

FORMATS = (".png", ".svg", ".pdf")


def plot_log(log: LogContents, out: Path, at: int | None = None) -> int:
    """Draw the map up to generation ``at`` (the whole flight without it); returns the generation drawn."""
    if out.suffix.lower() not in FORMATS:
        raise LogError(f"{out}: the plot must be one of {', '.join(FORMATS)}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import LogNorm
        from matplotlib.patches import Rectangle
    except ImportError:
        raise LogError("plots need matplotlib: pip install 'odour-planner[plots]'") from None
    mission = logged_mission(log)
    if not log.generations:
        raise LogError(f"{log.path}: the log holds no generation to plot")
    last = log.generations[-1].generation
    if at is not None and not 0 <= at <= last:
        raise LogError(f"--at {at}: the log holds generations 0 to {last}")
    gens = [g for g in log.generations if at is None or g.generation <= at]
    final = gens[-1]
    a = mission.area
    fig, ax = plt.subplots(figsize=(7, 7 * (a.y_max - a.y_min) / max(a.x_max - a.x_min, 1e-9) + 0.6))
    if mission.simulation is not None:
        plume = mean_plume(mission.simulation)  # the puff plume's time average, for a map
        xs = np.linspace(a.x_min, a.x_max, 200)
        ys = np.linspace(a.y_min, a.y_max, 200)
        field = plume(np.stack(np.meshgrid(xs, ys), axis=-1))
        top = max(float(field.max()), 1e-12)  # a log scale: the field spans orders of magnitude
        norm = LogNorm(vmin=top * 1e-3, vmax=top)
        mesh = ax.pcolormesh(
            xs, ys, np.clip(field, top * 1e-3, None), norm=norm, shading="auto", cmap="viridis"
        )
        fig.colorbar(mesh, ax=ax, label="concentration")
        true = plume.sources_xy
        ax.scatter(
            true[:, 0], true[:, 1], marker="*", s=220, c="red", edgecolors="white", label="true source"
        )
    tracks: dict[int, list[tuple[float, float]]] = {}
    for g in gens:
        for rid, p in zip(g.reported_ids, g.positions, strict=True):
            tracks.setdefault(rid, []).append(p)
    for _, points in sorted(tracks.items()):
        xy = np.array(points)
        ax.plot(xy[:, 0], xy[:, 1], "-", lw=0.7, alpha=0.8)
        ax.plot(xy[-1, 0], xy[-1, 1], "o", ms=3, color="white", mec="black", mew=0.5)
    side = mission.algorithm.territory_side
    for t in final.territories:
        for cx, cy in t["squares"]:
            ax.add_patch(
                Rectangle((cx - side / 2, cy - side / 2), side, side, fill=False, ec="orange", lw=1.2)
            )
    if final.declared_sources:
        d = np.array([[s["x"], s["y"]] for s in final.declared_sources])
        ax.scatter(d[:, 0], d[:, 1], marker="x", s=120, c="orange", linewidths=2.5, label="declared source")
    ax.add_patch(Rectangle((a.x_min, a.y_min), a.x_max - a.x_min, a.y_max - a.y_min, fill=False, ec="black"))
    ax.set_xlim(a.x_min, a.x_max)
    ax.set_ylim(a.y_min, a.y_max)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{mission.site.name}: generation {final.generation}, {len(tracks)} vehicles")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    try:
        fig.savefig(out, dpi=120, bbox_inches="tight")
    except OSError as exc:
        raise LogError(f"{out}: cannot write the plot ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return final.generation
