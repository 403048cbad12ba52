"""PNG pictures of fields and plots of observables (matplotlib, headless)."""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from .writers import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def black_yellow():
    """The paper's colour map for ρ_B/ρ: black at 0, yellow at 1 (through red)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list(
        "black_yellow", [(0.0, "#000000"), (0.55, "#c1272d"), (1.0, "#ffe600")]
    )


def save_fraction_png(
    path: str | os.PathLike,
    u2d: np.ndarray,
    Lx: float,
    Ly: float,
    t: float,
    title: str = "",
    y0: float = 0.0,
) -> None:
    """Picture of the bacteria fraction u = ρ_B/ρ (array of shape (ny, nx)) at time t; the
    bottom edge at height ``y0`` (a co-moving window's lab position)."""
    plt = _pyplot()
    aspect = Ly / Lx
    height = 5.5 if aspect >= 1 else max(5.5 * aspect, 2.0) + 0.8
    width = min(max(height / aspect + 1.6, 3.2), 9.0)
    fig, ax = plt.subplots(figsize=(width, height))
    im = ax.imshow(
        u2d,
        origin="lower",
        extent=(0, Lx, y0, y0 + Ly),
        cmap=black_yellow(),
        vmin=0,
        vmax=1,
        interpolation="nearest",
        aspect="equal",
    )
    fig.colorbar(im, ax=ax, label=r"$\rho_B/\rho$", shrink=0.8)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{title}  t = {t:g}".strip())
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def save_observables_plot(
    path: str | os.PathLike,
    obs: Mapping[str, np.ndarray],
    columns=("front_position", "roughness"),
    title: str = "",
) -> None:
    """Plot selected observables against time, one panel each."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(columns), 1, figsize=(6, 2.4 * len(columns)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, col in zip(axes, columns, strict=True):
        ax.plot(obs["t"], obs[col], "o-", ms=3)
        ax.set_ylabel(col.replace("_", " "))
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def capsule_outlines(x, y, theta, length, d0: float, n_cap: int = 10) -> np.ndarray:
    """Outline polygons of spherocylinders, shape (n_cells, 2 n_cap + 2, 2)."""
    r0 = 0.5 * d0
    phi = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_cap + 1)
    ux, uy = np.cos(theta)[:, None], np.sin(theta)[:, None]
    half = 0.5 * np.asarray(length)[:, None]
    # cap around the +u end, then around the -u end; angles relative to the axis
    a1 = theta[:, None] + phi[None, :]
    a2 = theta[:, None] + np.pi + phi[None, :]
    px = np.concatenate([x[:, None] + half * ux + r0 * np.cos(a1),
                         x[:, None] - half * ux + r0 * np.cos(a2)], axis=1)  # fmt: skip
    py = np.concatenate([y[:, None] + half * uy + r0 * np.sin(a1),
                         y[:, None] - half * uy + r0 * np.sin(a2)], axis=1)  # fmt: skip
    return np.stack([px, py], axis=-1)


def save_colony_png(
    path: str | os.PathLike,
    x,
    y,
    theta,
    length,
    d0: float,
    colour,
    c2d: np.ndarray,
    Lx: float,
    Ly: float,
    t: float,
    title: str = "",
    colour_label: str = "growth rate (µm/h)",
) -> None:
    """Cells drawn as capsules coloured by ``colour`` over the nutrient field ``c2d`` (ny, nx)."""
    from matplotlib.collections import PolyCollection

    plt = _pyplot()
    aspect = Ly / Lx
    fig, ax = plt.subplots(figsize=(7.5, min(max(6.0 * aspect, 3.0), 10.0)))
    im = ax.imshow(c2d, origin="lower", extent=(0, Lx, 0, Ly), cmap="Greys_r", alpha=0.9,
                   interpolation="nearest", aspect="equal")  # fmt: skip
    fig.colorbar(im, ax=ax, label="nutrient c", shrink=0.7, pad=0.02)
    if len(x):
        polys = capsule_outlines(np.asarray(x), np.asarray(y), np.asarray(theta), length, d0)
        pc = PolyCollection(polys, array=np.asarray(colour, float), cmap="viridis",
                            edgecolors="k", linewidths=0.1)  # fmt: skip
        ax.add_collection(pc)
        fig.colorbar(pc, ax=ax, label=colour_label, shrink=0.7, pad=0.02)
    ax.set_xlim(0, Lx)
    ax.set_ylim(0, Ly)
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_title(f"{title}  t = {t:g} h, {len(x)} cells".strip())
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
