"""PNG pictures of fields and plots of observables (matplotlib, headless)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .writers import atomic_path


def _pyplot():
    """pyplot, headless (Agg) unless the user has chosen a backend: pyplot already imported
    (e.g. ``%matplotlib inline`` in a notebook) or ``MPLBACKEND`` set."""
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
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
    _finish_fraction(plt, fig, ax, im, path, t, title)


def save_mesh_fraction_png(
    path: str | os.PathLike,
    points: np.ndarray,
    triangles: np.ndarray,
    u: np.ndarray,
    t: float,
    title: str = "",
) -> None:
    """Picture of the bacteria fraction u = ρ_B/ρ on a triangular mesh at time t: each cell
    (``triangles``, rows of three indices into ``points``, shape (n, 2)) drawn in its own
    value."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 5.5))
    im = ax.tripcolor(
        points[:, 0], points[:, 1], triangles, facecolors=u, cmap=black_yellow(), vmin=0,
        vmax=1, shading="flat",
    )  # fmt: skip
    ax.set_aspect("equal")
    _finish_fraction(plt, fig, ax, im, path, t, title)


def _finish_fraction(plt, fig, ax, im, path, t: float, title: str) -> None:
    """The colour bar, labels and title of a picture of ρ_B/ρ; write it (atomically), close it."""
    fig.colorbar(im, ax=ax, label=r"$\rho_B/\rho$", shrink=0.8)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{title}  t = {t:g}".strip())
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


#: roughness at or below this fraction of L_y is round-off of a planar front, not a measurement
ROUGHNESS_ROUNDOFF = 1e-9


@dataclass(frozen=True)
class Curve:
    """One line of an observables plot: a run, or the ensemble mean of one sweep point.

    Attributes
    ----------
    scene : Scene
        The scene of the run (of the point), which sets the axes and the reference lines.
    t : ndarray
        Sample times.
    values : dict of str to ndarray
        One array per observable column, shaped like ``t``.
    errors : dict of str to ndarray, optional
        Standard errors of ``values`` (drawn as a band mean ± SE); none for a single run.
    label : str
        Legend text (empty: no legend entry).
    """

    scene: Any
    t: np.ndarray
    values: Mapping[str, np.ndarray]
    errors: Mapping[str, np.ndarray] | None = None
    label: str = ""


def theory_speeds(scene) -> dict[str, Any]:
    r"""The reference speeds of a continuum scene (empty for agents or without growth/diffusion).

    Returns ``{"v_star": v*, "lambda_star": λ*, "mean_field": bool}`` with
    :math:`v^* = 2\sqrt{\gamma D_B C_0}` (NBNL: :math:`2 C_0\sqrt{\gamma D_B}`) and
    :math:`\lambda^*` from `pdebact.theory.pulled_front_speed` and `pdebact.theory.decay_rate`;
    ``mean_field`` is true when the scene has no noise (then Bramson's lag applies).
    """
    from .. import theory

    if scene.kind != "continuum" or not (scene.has("growth") and scene.has("bacteria_diffusion")):
        return {}
    e = scene.effects
    args = (e.growth.gamma, e.bacteria_diffusion.D_B, scene.initial.C0)
    nonlinear = bool(e.bacteria_diffusion.nonlinear)
    if scene.initial.C0 <= 0:
        return {}
    return {
        "v_star": theory.pulled_front_speed(*args, nonlinear=nonlinear),
        "lambda_star": theory.decay_rate(*args, nonlinear=nonlinear),
        "mean_field": not scene.has("noise"),
    }


def bramson_speed_samples(t: np.ndarray, v: float, lam: float) -> np.ndarray:
    r"""Bramson's speed over each sample interval, as the ``speed`` column measures it.

    ``speed`` at :math:`t_k` is the backward difference over :math:`[t_{k-1}, t_k]`, so its
    pulled-front value is the mean of :math:`v^* - 3/(2\lambda^* t)` over that interval
    (`pdebact.theory.bramson_mean_speed`); NaN at the first sample and where
    :math:`t_{k-1} = 0`.
    """
    from ..theory import bramson_mean_speed

    t = np.asarray(t, dtype=float)
    out = np.full(t.shape, np.nan)
    for k in range(1, t.size):
        if t[k - 1] > 0 and t[k] > t[k - 1]:
            out[k] = bramson_mean_speed(v, lam, t[k - 1], t[k])
    return out


def _panels(scene) -> tuple[list[tuple[str, str]], str, float]:
    """(column, axis label) per panel, the x-axis label and the factor from t to x."""
    if scene.kind == "agents":
        k_div = scene.effects.growth.k_div if scene.has("growth") else None
        cols = [
            ("n_cells", "cells N"),
            ("covered_area", "covered area (µm²)"),
            ("speed", "front speed (µm/h)"),
            ("roughness", r"roughness $\sigma_f$ (µm)"),
        ]
        if scene.initial.get("inoculum") == "point":  # a radial colony
            cols = cols[:1] + [
                ("radius_area", r"radius $R_A$ (µm)"), ("radial_speed", "radial speed (µm/h)"),
                ("radial_roughness", r"roughness $\sigma_r$ (µm)"), ("branches", "branches"),
            ]  # fmt: skip
        if k_div is None:
            return cols, "t (h)", 1.0
        return cols, r"$t\,k_{div}$", float(k_div)
    if scene.domain.get("shape") == "disk":
        cols = [
            ("radius_area", r"radius $R_A = \sqrt{A/\pi}$"), ("radial_speed", "radial speed"),
            ("radial_roughness", r"roughness $\sigma_r$"), ("branches", "branches"),
        ]  # fmt: skip
        return cols, "t", 1.0
    cols = [("front_position", "front position"), ("speed", "front speed"),
            ("roughness", r"roughness $\sigma_h$")]  # fmt: skip
    return cols, "t", 1.0


def _rough_enough(curves: list[Curve]) -> bool:
    """Whether any curve's continuum roughness is above round-off (`ROUGHNESS_ROUNDOFF` L_y)."""
    for c in curves:
        r = np.asarray(c.values.get("roughness", []), dtype=float)
        if r.size and np.nanmax(np.abs(r), initial=0.0) > ROUGHNESS_ROUNDOFF * c.scene.domain.Ly:
            return True
    return False


def observables_figure(curves: list[Curve], title: str = ""):
    r"""The observables plot of runs or sweep points, with the theory as reference lines.

    Continuum scenes: front position, speed and (only when above round-off, see
    `ROUGHNESS_ROUNDOFF`) roughness against t. The speed panel carries the pulled-front speed
    :math:`v^*` (`theory_speeds`) as a dashed line and, for mean-field scenes, Bramson's
    :math:`v^* - 3/(2\lambda^* t)` averaged over each sample interval (`bramson_speed_samples`)
    as a dotted one. Agent scenes: N, covered area, speed and :math:`\sigma_f` against
    :math:`t\,k_{div}`. Curves with ``errors`` get a band mean ± SE.

    Parameters
    ----------
    curves : list of Curve
        At least one; all of the same kind of scene.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    scene0 = curves[0].scene
    panels, xlabel, scale = _panels(scene0)
    hidden = ""
    if scene0.kind == "continuum" and not _rough_enough(curves):
        panels = [p for p in panels if p[0] != "roughness"]
        hidden = f"roughness ≤ {ROUGHNESS_ROUNDOFF:g} L_y (round-off): not shown"
    present = set().union(*(c.values for c in curves))
    panels = [p for p in panels if p[0] in present]
    fig, axes = plt.subplots(len(panels), 1, figsize=(6.4, 2.3 * len(panels) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    refs: dict[tuple, str] = {}  # reference lines drawn once per distinct value
    for curve in curves:
        x = np.asarray(curve.t, dtype=float) * scale
        colour = None
        for ax, (col, _) in zip(axes, panels, strict=True):
            if col not in curve.values:
                continue
            y = np.asarray(curve.values[col], dtype=float)
            kw = {"color": colour} if colour else {}
            label = (curve.label or None) if ax is axes[0] else None
            (line,) = ax.plot(x, y, "o-", ms=2.5, lw=1.2, label=label, **kw)
            colour = line.get_color()
            if curve.errors is not None and col in curve.errors:
                se = np.asarray(curve.errors[col], dtype=float)
                if np.isfinite(se).any():
                    ax.fill_between(x, y - se, y + se, color=colour, alpha=0.25, lw=0)
        th = theory_speeds(curve.scene)
        speed = "speed" if "speed" in present else "radial_speed"
        if th and speed in present:
            ax = axes[[p[0] for p in panels].index(speed)]
            v, lam = th["v_star"], th["lambda_star"]
            if ("v", v) not in refs:
                refs[("v", v)] = colour
                one = len({theory_speeds(c.scene).get("v_star") for c in curves}) == 1
                ax.axhline(v, color="k" if one else colour, ls="--", lw=1,
                           label=f"$v^* = {v:.4g}$")  # fmt: skip
            if th["mean_field"] and speed == "speed" and ("b", v, lam) not in refs:
                refs[("b", v, lam)] = colour
                b = bramson_speed_samples(curve.t, v, lam)
                one = len({tuple(theory_speeds(c.scene).values()) for c in curves}) == 1
                ax.plot(x, b, color="k" if one else colour, ls=":", lw=1.4,
                        label=r"$v^* - 3/(2\lambda^* t)$ (Bramson)")  # fmt: skip
            _speed_limits(ax, curves, v)
    for ax, (_, label) in zip(axes, panels, strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if handles and len(handles) <= 14:
            ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel(xlabel)
    head = title
    if any(c.errors is not None for c in curves):
        head = f"{title}: mean ± SE".strip(": ")
    if hidden:
        head = f"{head}\n{hidden}" if head else hidden
    if head:
        axes[0].set_title(head, fontsize=10)
    fig.tight_layout()
    return fig


def _speed_limits(ax, curves: list[Curve], v: float) -> None:
    """Keep the speed axis on the measured speeds and v* (Bramson's early-time dip is cut)."""
    vals = [  # the early transient (the first tenth of the run) may dip far below
        np.asarray(c.values["speed"], dtype=float)[np.asarray(c.t) >= 0.1 * np.max(c.t)]
        for c in curves
        if "speed" in c.values
    ]
    vals = np.concatenate(vals) if vals else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    lo = min(float(vals.min()) if vals.size else v, v)
    hi = max(float(vals.max()) if vals.size else v, v)
    pad = 0.08 * (hi - lo) if hi > lo else 0.1 * abs(v) + 1e-12
    ax.set_ylim(lo - pad, hi + pad)


def save_observables_plot(path: str | os.PathLike, curves: list[Curve], title: str = "") -> None:
    """Write `observables_figure` of ``curves`` as a PNG (atomically)."""
    plt = _pyplot()
    fig = observables_figure(curves, title=title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def save_run_plot(path: str | os.PathLike, scene, observables: Mapping[str, np.ndarray]) -> None:
    """``observables.png`` of one run: `observables_figure` of its observables."""
    values = {k: v for k, v in observables.items() if k != "t"}
    curve = Curve(scene, np.asarray(observables["t"]), values)
    save_observables_plot(path, [curve], title=scene.name)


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
