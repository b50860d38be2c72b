"""Figures of the puff plume of paper-4-sources-puff: a snapshot, and its time average beside the GDM.

    PYTHONPATH=. python benchmarks/puff_figures.py [--seed 0] [--average-s 1200]

Writes docs/figures/puff-snapshot.png (the field at t = 300 s, with the puffs' centres) and
docs/figures/puff-mean.png (the time average over ``--average-s`` seconds from t = 300 s, sampled every
second, beside the equivalent steady GDM of equation (2), on one colour scale).
White contours: the mission's gas threshold. Run once; the PNGs are committed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm

from planner.mission import load_mission
from planner.world.build import gas_field, mean_plume
from planner.world.puff import PuffField

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4-sources-puff.toml"
FIGURES = ROOT / "docs" / "figures"
FLOOR = 0.01
"""Lowest concentration drawn (a log scale: the field spans orders of magnitude)."""


def draw(ax, xs, ys, c, threshold, sources, norm, title):  # type: ignore[no-untyped-def]
    mesh = ax.pcolormesh(xs, ys, np.clip(c, FLOOR, None), norm=norm, shading="auto", cmap="viridis")
    ax.contour(xs, ys, c, levels=[threshold], colors="white", linewidths=0.8)
    ax.plot([s.x for s in sources], [s.y for s in sources], "r+", ms=10, mew=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x m (wind toward +x)")
    ax.set_ylabel("y m")
    ax.set_title(title, fontsize=10)
    return mesh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--average-s", type=float, default=1200.0)
    args = parser.parse_args()
    mission = load_mission(MISSION)
    sim = mission.simulation
    assert sim is not None
    a, threshold = mission.area, mission.algorithm.gas_threshold
    field = gas_field(sim, np.random.default_rng(args.seed), a)
    assert isinstance(field, PuffField)

    fine = np.linspace(a.x_min, a.x_max, 201), np.linspace(a.y_min, a.y_max, 201)
    grid = np.stack(np.meshgrid(*fine), axis=-1)
    snapshot = field.concentration(grid, 300.0)
    norm = LogNorm(vmin=FLOOR, vmax=10.0)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    mesh = draw(
        ax, *fine, snapshot, threshold, sim.sources, norm, "Puff plume at t = 300 s (dots: puff centres)"
    )
    inside = (field.positions >= [a.x_min, a.y_min]).all(axis=1) & (
        field.positions <= [a.x_max, a.y_max]
    ).all(axis=1)
    ax.scatter(*field.positions[inside].T, s=2, c="white", alpha=0.5, linewidths=0)
    fig.colorbar(mesh, ax=ax, label="concentration (log)")
    fig.tight_layout()
    fig.savefig(FIGURES / "puff-snapshot.png", dpi=110)
    plt.close(fig)

    coarse = np.linspace(a.x_min, a.x_max, 101), np.linspace(a.y_min, a.y_max, 101)
    grid = np.stack(np.meshgrid(*coarse), axis=-1)
    times = np.arange(300.0, 300.0 + args.average_s, 1.0)
    average = np.zeros(grid.shape[:-1])
    for t in times:
        average += field.concentration(grid, t)
    average /= len(times)
    gdm = mean_plume(sim)
    steady = gdm(grid)
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5.0))
    draw(
        axes[0], *coarse, average, threshold, sim.sources, norm, f"Puff plume, mean over {args.average_s:g} s"
    )
    mesh = draw(
        axes[1],
        *coarse,
        steady,
        threshold,
        sim.sources,
        norm,
        f"Equation (2), u = {gdm.model.wind_speed:g} m/s, k = K = {gdm.model.diffusion:g} m$^2$/s",
    )
    fig.colorbar(mesh, ax=list(axes), label="concentration (log)")
    fig.savefig(FIGURES / "puff-mean.png", dpi=110)
    plt.close(fig)
    print(f"wrote {FIGURES / 'puff-snapshot.png'} and {FIGURES / 'puff-mean.png'}")


if __name__ == "__main__":
    main()
