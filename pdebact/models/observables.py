r"""Measurements of a continuum state: pure functions of the fields, plus the row sampler.

Definitions (the columns of ``observables.csv``):

- ``front_position`` :math:`= L_x^{-1}\int \rho_B/\rho\; d\Omega` (the paper's colony size per unit
  width; with the colony below the front it is the mean front height);
- ``speed``: its time derivative, the backward difference between successive samples (NaN at the
  first sample);
- ``roughness`` :math:`\sigma_h`: the standard deviation over x of the column front heights
  h(x), where h is the largest y at which :math:`u = \rho_B/\rho` crosses ½, located to sub-cell
  precision by linear interpolation between the topmost cell with u > ½ and the one above it
  (a column with no such cell has h = 0, or in a window the top of its highest retired colonised
  cell; one whose top cell has u > ½ has h = L_y). A planar front thus has zero roughness
  exactly, whatever its position relative to the cells;
- ``mass_bacteria`` :math:`= \int\rho_B`, ``mass_total`` :math:`= \int(\rho_B + c)`.

With a co-moving window (`pdebact.models.window`) every column is in the lab frame. A retired cell
is colonised (u > ½) or exhausted (no nutrient left to grow on). What nutrient a colonised one
still holds is consumed there within a time of order :math:`1/(\gamma\rho_B)`: it counts as
fully colonised (u = 1), an exhausted uncolonised one as empty, so the front position adds
``retired_colonised`` cells (the window's offset ``window_y0`` when only colonised rows were
retired), and both
``mass_bacteria`` and ``mass_total`` add the retired :math:`\rho_B + c` (``mass_total`` thus grows
by the far-field rows the window added ahead, :math:`C_0` each). ``window_y0`` is a column too.

On a round plate (``domain.shape = "disk"``) the columns are the radial ones of
`pdebact.models.radial` and the masses, every sum weighted by the cell areas (`DiskSampler`).
"""

from __future__ import annotations

import math

import numpy as np

from .radial import RADIAL_COLUMNS, RadialRow, angular_bins, outermost_crossing

CONTINUUM_COLUMNS = ("t", "front_position", "speed", "roughness", "mass_bacteria", "mass_total")


def bacteria_fraction(rho_b: np.ndarray, c: np.ndarray) -> np.ndarray:
    r""":math:`u = \rho_B/(\rho_B + c)`, 0 where the total density is 0."""
    rho = rho_b + c
    u = np.zeros_like(rho)
    np.divide(rho_b, rho, out=u, where=rho > 0)
    return u


def continuum_fields(rho_b: np.ndarray, c: np.ndarray) -> dict[str, np.ndarray]:
    r"""The fields a continuum state is written as (VTK): :math:`\rho_B`, :math:`c`,
    :math:`\rho = \rho_B + c` and :math:`u = \rho_B/\rho`."""
    return {"rho_B": rho_b, "c": c, "rho": rho_b + c, "u": bacteria_fraction(rho_b, c)}


def front_position(u: np.ndarray, cell_volume: float, Lx: float) -> float:
    r""":math:`L_x^{-1}\sum_i u_i V_i` for cells of equal volume."""
    return float(u.sum() * cell_volume / Lx)


def front_heights(
    u2d: np.ndarray, y: np.ndarray, level: float = 0.5, below: np.ndarray | None = None
) -> np.ndarray:
    """Per-column height of the topmost crossing of ``level`` (see the module docstring).

    Parameters
    ----------
    u2d : ndarray, shape (ny, nx)
        Bacteria fraction, row j at height ``y[j]``.
    y : ndarray, shape (ny,)
        Cell-centre heights, increasing, equally spaced.
    below : ndarray, shape (nx,), optional
        The height of a column that has no cell above ``level`` (its front lies below the rows
        given: a co-moving window's ``retired_top``); 0 if not given.
    """
    ny, nx = u2d.shape
    above = u2d > level
    any_above = above.any(axis=0)
    top = ny - 1 - np.argmax(above[::-1, :], axis=0)  # topmost row with u > level
    cols = np.arange(nx)
    dy = y[1] - y[0] if ny > 1 else 1.0
    h = np.zeros(nx) if below is None else np.array(below, dtype=float)
    inner = any_above & (top < ny - 1)
    j = top[inner]
    u0 = u2d[j, cols[inner]]
    u1 = u2d[j + 1, cols[inner]]
    h[inner] = y[j] + dy * (u0 - level) / (u0 - u1)
    h[any_above & (top == ny - 1)] = y[-1] + 0.5 * dy
    return h


def roughness(h: np.ndarray) -> float:
    r""":math:`\sigma_h = \langle (h - \bar h)^2\rangle_x^{1/2}` (population standard deviation)."""
    return float(np.std(h))


class ContinuumSampler:
    """Computes one row of ``observables.csv`` from a continuum model (what is measured).

    Parameters
    ----------
    window : bool
        The scene has a co-moving window: lab-frame sums and the ``window_y0`` column.
    """

    def __init__(self, window: bool = False) -> None:
        self._last: tuple[float, float] | None = None
        self.columns = CONTINUUM_COLUMNS + (("window_y0",) if window else ())

    def __call__(self, model) -> dict[str, float]:
        grid = model.grid
        rho_b, c = model.rho_b, model.c
        vol = grid.cell_volume
        win = getattr(model, "window", None)
        u = bacteria_fraction(rho_b, c)
        xf = front_position(u, vol, grid.Lx)
        y0, below = 0.0, None
        m_b, m_c = float(rho_b.sum()), float(c.sum())
        if win is not None:
            y0, below = win.y0, win.retired_top
            xf += win.retired_colonised * vol / grid.Lx
            m_b += win.retired_rho_b + win.retired_c
        h = front_heights(u.reshape(grid.ny, grid.nx), grid.y_centres() + y0, below=below)
        speed = math.nan
        if self._last is not None and model.t > self._last[0]:
            speed = (xf - self._last[1]) / (model.t - self._last[0])
        self._last = (model.t, xf)
        row = {
            "t": float(model.t),
            "front_position": xf,
            "speed": speed,
            "roughness": roughness(h),
            "mass_bacteria": m_b * vol,
            "mass_total": (m_b + m_c) * vol,
        }
        if win is not None:
            row["window_y0"] = y0
        return row

    def state(self) -> list[float]:
        """What the sampler remembers (for checkpoints)."""
        return [] if self._last is None else list(self._last)

    def set_state(self, state) -> None:
        self._last = tuple(state) if len(state) else None


#: the columns of a disk's ``observables.csv``: the radial ones of `pdebact.models.radial`
DISK_COLUMNS = ("t",) + RADIAL_COLUMNS + ("mass_bacteria", "mass_total")


class RaySampler:
    r"""Samples a cell field of an unstructured mesh along rays from the centre.

    ``n_rays`` rays at the angles :math:`\theta_k = 2\pi(k + \tfrac12)/n_{rays}` (the centres
    of the angular bins of `pdebact.models.radial`), each sampled at radii ``j * dr`` up to the
    rim. A sample is the linear interpolation of the cell values over the Delaunay triangle of
    cell centroids that holds it (exact for a field linear in x and y); samples outside the
    centroids' hull (within about half a cell of the rim) take the nearest cell's value. The
    weights are computed once: sampling is one sparse product per call.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, radius: float, n_rays: int, dr: float):
        from scipy import sparse
        from scipy.spatial import Delaunay, cKDTree

        self.n_rays, self.dr = int(n_rays), float(dr)
        n_r = int(radius / dr) + 1
        theta = 2.0 * np.pi * (np.arange(self.n_rays) + 0.5) / self.n_rays
        r = np.arange(n_r) * dr
        px = (np.cos(theta)[:, None] * r[None, :]).ravel()
        py = (np.sin(theta)[:, None] * r[None, :]).ravel()
        pts = np.column_stack([px, py])
        centres = np.column_stack([x, y])
        tri = Delaunay(centres)
        simplex = tri.find_simplex(pts)
        inside = simplex >= 0
        rows = np.arange(pts.shape[0])
        T = tri.transform[simplex[inside]]  # (m, 3, 2): the affine map to barycentric coords
        b = np.einsum("mij,mj->mi", T[:, :2, :], pts[inside] - T[:, 2, :])
        bary = np.column_stack([b, 1.0 - b.sum(axis=1)])
        verts = tri.simplices[simplex[inside]]
        _, nearest = cKDTree(centres).query(pts[~inside])
        data = np.concatenate([bary.ravel(), np.ones(nearest.size)])
        ri = np.concatenate([np.repeat(rows[inside], 3), rows[~inside]])
        ci = np.concatenate([verts.ravel(), nearest])
        self.weights = sparse.csr_matrix((data, (ri, ci)), shape=(pts.shape[0], x.size))
        self.shape = (self.n_rays, n_r)

    def __call__(self, f: np.ndarray) -> np.ndarray:
        """The samples, shape ``(n_rays, n_r)``."""
        return (self.weights @ f).reshape(self.shape)


class DiskSampler:
    """Computes one row of a disk's ``observables.csv`` (`DISK_COLUMNS`).

    The colony's area is :math:`A = \\sum_i V_i u_i`; its boundary :math:`r(\\theta)` is the
    outermost crossing of u = ½ along the rays of a `RaySampler` (one per angular bin of arc
    ``cell_size`` at the rim, radial samples every quarter cell); the masses are
    :math:`\\sum_i V_i \\rho_B` and :math:`\\sum_i V_i(\\rho_B + c)`.
    """

    columns = DISK_COLUMNS

    def __init__(self, grid) -> None:
        self.grid = grid
        n_rays = angular_bins(grid.radius, grid.cell_size)
        self.rays = RaySampler(grid.x, grid.y, grid.radius, n_rays, 0.25 * grid.cell_size)
        self.radial = RadialRow()

    def __call__(self, model) -> dict[str, float]:
        vol = self.grid.volumes
        rho_b, c = model.rho_b, model.c
        u = bacteria_fraction(rho_b, c)
        r_theta = outermost_crossing(self.rays(u), self.rays.dr)
        row = {"t": float(model.t)}
        row.update(self.radial(model.t, float(np.dot(vol, u)), r_theta))
        row["mass_bacteria"] = float(np.dot(vol, rho_b))
        row["mass_total"] = float(np.dot(vol, rho_b + c))
        return row

    def state(self) -> list[float]:
        return self.radial.state()

    def set_state(self, state) -> None:
        self.radial.set_state(state)
