r"""Radial observables of a colony grown from a point: pure functions shared by both models.

A colony on a round plate (continuum ``domain.shape = "disk"``) or grown from a point inoculum
(agents ``initial.inoculum = "point"``) is described about its centre :math:`\bm x_0` in polar
coordinates :math:`(r, \theta)`. The columns of ``observables.csv`` are the same for both
models (`RADIAL_COLUMNS`):

- ``radius_area`` :math:`R_A = \sqrt{A/\pi}`, A the colony's area (continuum:
  :math:`\int u\,d\Omega`, :math:`u = \rho_B/\rho`; agents: the covered area :math:`A_C`);
- ``radius_boundary`` :math:`\bar r`: the mean over angular bins of the boundary radius
  :math:`r(\theta)`, the largest r in the bin where the colony is (continuum: the outermost
  crossing of u = ½ along the bin's central ray, located between samples by linear
  interpolation; agents: the largest centre distance of a cell in the bin);
- ``radial_speed``: :math:`dR_A/dt`, the backward difference between successive samples (NaN at
  the first);
- ``radial_roughness`` :math:`\sigma_r = \langle (r(\theta) - \bar r)^2\rangle_\theta^{1/2}`;
- ``branches``: the number of local maxima of :math:`r(\theta)` (on the circle) whose
  topographic prominence is at least ``prominence`` (default a tenth of :math:`\bar r`): a
  branch must stand out of the valleys on both sides of it by that much.

Empty bins (no colony in them) are left out of :math:`\bar r` and :math:`\sigma_r`, and count as
:math:`r = 0` for the branches.
"""

from __future__ import annotations

import math

import numpy as np

RADIAL_COLUMNS = (
    "radius_area", "radius_boundary", "radial_speed", "radial_roughness", "branches",
)  # fmt: skip

#: default branch prominence, as a fraction of the mean boundary radius
PROMINENCE_FRACTION = 0.1


def area_radius(area: float) -> float:
    r""":math:`R_A = \sqrt{A/\pi}` (0 for an empty colony)."""
    return math.sqrt(max(area, 0.0) / math.pi)


def angular_bins(radius: float, width: float, least: int = 8) -> int:
    """Number of equal angular bins whose arc at ``radius`` is about ``width`` long (at least
    ``least``)."""
    if not (radius > 0 and width > 0):
        return least
    return max(least, int(2.0 * math.pi * radius // width))


def polar(
    x: np.ndarray, y: np.ndarray, centre: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    r"""``(r, θ)`` of points about ``centre``, θ in :math:`[0, 2\pi)`."""
    dx, dy = np.asarray(x) - centre[0], np.asarray(y) - centre[1]
    return np.hypot(dx, dy), np.mod(np.arctan2(dy, dx), 2.0 * np.pi)


def bin_max_radius(r: np.ndarray, theta: np.ndarray, n_bins: int) -> np.ndarray:
    """Largest r per angular bin of the points (NaN for an empty bin)."""
    out = np.full(n_bins, -np.inf)
    if r.size:
        b = np.minimum((theta * (n_bins / (2.0 * np.pi))).astype(np.int64), n_bins - 1)
        np.maximum.at(out, b, r)
    out[np.isinf(out)] = np.nan
    return out


def outermost_crossing(u: np.ndarray, dr: float, level: float = 0.5) -> np.ndarray:
    r"""Per ray, the largest radius where ``u`` crosses ``level`` from above.

    Parameters
    ----------
    u : ndarray, shape (n_rays, n_r)
        Samples along each ray at radii ``k * dr``, k = 0 … n_r − 1.
    dr : float
        Radial sample spacing.

    Returns
    -------
    ndarray, shape (n_rays,)
        Between the outermost sample above ``level`` and the next one by linear interpolation;
        ``(n_r − 1) dr`` where the last sample is above; NaN where no sample is.
    """
    n_rays, n_r = u.shape
    above = u > level
    any_above = above.any(axis=1)
    k = n_r - 1 - np.argmax(above[:, ::-1], axis=1)  # outermost sample above
    out = np.full(n_rays, np.nan)
    inner = any_above & (k < n_r - 1)
    rows = np.nonzero(inner)[0]
    u0, u1 = u[rows, k[inner]], u[rows, k[inner] + 1]
    out[inner] = (k[inner] + (u0 - level) / (u0 - u1)) * dr
    out[any_above & (k == n_r - 1)] = (n_r - 1) * dr
    return out


def count_branches(r_theta: np.ndarray, prominence: float) -> int:
    """Local maxima of a periodic sequence whose prominence is at least ``prominence``.

    The prominence of a maximum is its height above the higher of the two lowest points
    between it and the nearest higher sample on either side (going round the circle); the
    highest sample's reference is the lowest sample of the whole sequence. NaN counts as 0.
    """
    from scipy.signal import find_peaks

    h = np.nan_to_num(np.asarray(r_theta, dtype=float), nan=0.0)
    n = h.size
    if n < 3 or not prominence > 0 or np.ptp(h) < prominence:
        return 0
    # the sequence three times over: a peak of the middle copy sees its whole neighbourhood
    peaks, _ = find_peaks(np.concatenate([h, h, h]), prominence=prominence)
    return int(np.count_nonzero((peaks >= n) & (peaks < 2 * n)))


def boundary_statistics(
    r_theta: np.ndarray, prominence: float | None = None
) -> tuple[float, float, int]:
    r"""``(radius_boundary, radial_roughness, branches)`` of a boundary :math:`r(\theta)` given
    per angular bin (NaN for an empty bin); ``prominence`` defaults to `PROMINENCE_FRACTION`
    of the mean radius."""
    filled = r_theta[np.isfinite(r_theta)]
    if not filled.size:
        return math.nan, math.nan, 0
    mean = float(filled.mean())
    if prominence is None:
        prominence = PROMINENCE_FRACTION * mean
    return mean, float(filled.std()), count_branches(r_theta, prominence)


class RadialRow:
    """The radial columns of one sample, with the memory ``radial_speed`` needs.

    ``__call__(t, area, r_theta)`` returns the dict of `RADIAL_COLUMNS`; `state` and
    `set_state` carry the last sample through a checkpoint.
    """

    columns = RADIAL_COLUMNS

    def __init__(self, prominence: float | None = None) -> None:
        self.prominence = prominence
        self._last: tuple[float, float] | None = None

    def __call__(self, t: float, area: float, r_theta: np.ndarray) -> dict[str, float]:
        R = area_radius(area)
        speed = math.nan
        if self._last is not None and t > self._last[0]:
            speed = (R - self._last[1]) / (t - self._last[0])
        self._last = (float(t), R)
        mean, sigma, branches = boundary_statistics(r_theta, self.prominence)
        return {
            "radius_area": R,
            "radius_boundary": mean,
            "radial_speed": speed,
            "radial_roughness": sigma,
            "branches": int(branches),
        }

    def state(self) -> list[float]:
        return [] if self._last is None else list(self._last)

    def set_state(self, state) -> None:
        self._last = tuple(state) if len(state) else None
