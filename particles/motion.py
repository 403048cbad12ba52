r"""Overdamped mechanics with an adaptive explicit Euler step.

Equations of motion (paper Eqs. 2.2–2.3), for each cell with total contact force F and torque τ
(:mod:`particles.forces`):

    dr/dt = F / (ζ l),        dθ/dt = ω = 12 τ / (ζ l³)          (µm/h, rad/h)

with ζ the friction per unit length (Pa·h) and l the cylinder length. To keep the mobility finite
for very short rods we use the guarded length ``l_eff = max(l, d0)`` in both equations (a rod
shorter than its diameter is dragged like a rod of length d0). With the paper's parameters every
cell has ``l >= l_d = d0``, so the guard never changes the paper's dynamics.

Adaptive step
-------------
Forces are evaluated at the current positions and every cell moves by one explicit Euler step
(``r += dt v``, ``θ += dt ω``, positions wrapped into the box). The step is

    dt = min(t_remaining,
             max_move d0 / max_i |v_i|,                       (centre displacement)
             max_move d0 / max_i |ω_i| (l_i/2 + r0),           (cap-tip displacement by rotation)
             safety / max_i Λ_i)                               (stiffness)

The first two bounds say that no cell centre and no cap tip moves more than ``max_move d0`` in a
step. They control the accuracy: for a relaxing Hertz pair, ``dh/dt = -a h^{3/2}``, expanding one
Euler step in ``u = h^{-1/2}`` gives a relative excess of ``(3/2) max_move d0 / h`` per unit of
``u``, i.e. a relative error of h of about ``max_move d0 / h`` once h has decayed well below h0.

The third bound is a stability (stiffness) bound. Linearising the contact forces, the
displacements obey ``dq/dt = -M K q`` with M the (diagonal) mobility and ``K = Σ_c k_c g_c g_cᵀ``
(``k_c = dF/dh``, ``g_c = ∂h_c/∂q``). The eigenvalues of MK are those of
``Σ_c k_c v_c v_cᵀ``, ``v_c = M^{1/2} g_c``, and Cauchy–Schwarz on each contact term gives
``xᵀ(Σ_c k_c v_c v_cᵀ)x <= Σ_i |x_i|² Σ_{c∋i} k_c |v_c|²``, so the spectral radius is at most
``max_i Λ_i`` with ``Λ_i = Σ_{c∋i} k_c (μ_i + μ_j)`` and ``μ = |v_c,i|²`` the normal mobility of
the contact point (translation plus rotation). Explicit Euler is stable for ``Λ dt < 2`` and
non-oscillatory for ``Λ dt < 1``; ``safety = 1`` (default) keeps a jammed colony (large
stiffness, small velocities) from the Euler instability that the displacement bounds cannot see.
(The geometric stiffness ``~F/r`` from the rotation of the contact normal is smaller by ``~h/d0``
and is left out; ``Λ`` itself is a Gershgorin-type over-estimate.) For Hertz contacts
``k ∝ h^{1/2}`` so this bound is mild for small overlaps; the stiff-contact estimate
``0.01 ζ/E ≈ 7e-6 h`` of fixed-step codes is far more conservative. Measured on a dense colony
(3908 cells at C0 = 100, largest overlap 0.21 µm, 0.1 h): safety 0.5 and 1.0 end within
8e-3 µm of each other (below ``max_move d0``) and 1.0 takes half the sub-steps (1919 vs 3806).

Torque chatter
--------------
The force acts at the closest points of the two axes, and for two nearly parallel rods the
closest point jumps from one end of the overlap to the other as their relative angle passes
zero: the torque is discontinuous there (e.g. a short daughter cell pressed between two
neighbours, ω flipping between about ±750 rad/h every sub-step). Explicit Euler then chatters
across the switching orientation, and the tip-rotation bound makes every cell of the colony take
sub-steps of ``max_move d0 / (|ω| (l/2 + r0))`` (≈ 1e-5 h) for it. Each cell therefore brackets
its switching points: when its ω changes sign from one sub-step to the next, its rotation per
sub-step is capped at half of its last rotation (and the cap halves again at every further
flip); without a flip the cap grows by ``CAP_GROWTH`` = 1.2 per sub-step and is dropped once it
exceeds the rotation bound. A capped cell does not set the step. The cell thus converges onto
the switching orientation (the Filippov sliding solution of the discontinuous dynamics) instead of
oscillating around it with amplitude ``max_move d0``; its orientation stays within the bracket of
its last two sub-steps. On the dense colony above this halves the sub-steps (772 → 382 per
0.01 h; the rest are set by the stiffness bound).

Resting cells
-------------
Deep inside a starved colony most cells neither grow nor move, yet integrating them costs as much
as integrating the growing front. With a :class:`RestState` (``relax(..., rest=, grown=)``) a
*quiet* cell is held in place (like ``held``) for a whole call, and pairs of two held cells are
not evaluated. Each cell carries a **budget**: the motion (µm) it may still leave out over the
run, ``params.rest_lag d0`` at the start and never refilled, and its **speed** measured over the
last call in which it was integrated (net centre displacement plus cap-tip displacement by
rotation, over the span: a cell chattering about a torque switch has a large ω but no net
motion). In a call of span T:

1. a cell is *quiet* when its lag ``L = speed T + grown/2`` (``grown``: its length change since
   the last call, ``inf`` when just born) satisfies ``L <= rest_speed T`` and its budget covers
   ``L`` plus a reserve of ``REST_RESERVE rest_speed T`` for what its neighbours may push it by;
2. a quiet cell *rests* when every neighbour (axis distance below ``d0 + skin``) is quiet too:
   anything near it that changed (grew, was born, moved faster than ``rest_speed``) keeps it
   integrated;
3. after the call every resting cell is charged ``L`` plus the displacement of each of its
   integrated neighbours over the call (an upper estimate of how far they would have carried
   it). If a charge exceeds the budget the call is redone from its start with those cells
   integrated (``info.redos``; after :data:`MAX_REDOS` with every cell), so an accepted call
   never overdraws a budget. An integrated cell that was not a neighbour of a resting cell at
   the start but touches it at the end (it moved further than the skin) is charged to it too.
   Integrated cells always feel resting cells: only pairs of two held cells are left out.

So the motion a cell leaves out over the whole run is at most ``rest_lag d0`` (default
``0.01 d0``, the ``max_move`` of one sub-step) to first order in T. The colony is not the fully
integrated one to that accuracy everywhere: what resting leaves out perturbs the integrated
cells, and a jammed colony amplifies perturbations like any other (1e-6 µm on one cell of a
starved 200-rod strip grows to 1e-2 µm in 4 h; halving ``max_move`` and ``safety`` changes it by
3e-2 µm, and by 0.4 µm once cells divide). ``tests/test_agents.py`` checks that resting changes
such a colony by less than ``rest_lag d0`` and less than a tenth of what halving the step does.

Measured on a starved C0 = 10 colony (2874 cells at 300 h, 12 sub-steps per 0.01 h;
``python -m validation.resting RUN``): its interior moves at 1e-5–1e-3 µm/h; with ``rest_speed``
3.3e-5 µm/h (``"auto"`` for a 300 h run) 12% of the cells rest and a call takes 4% less time,
with 1e-4 28% rest and 16% less, with 1e-3 58% and 39% less; with no cell resting the
bookkeeping costs 4%. A budget lasts ``rest_lag d0 / speed``: at 1e-3 µm/h the resting cells
fall from 1587 to 929 over 20 h as budgets run out.

In the agents-paper colony at 90 h (32 003 cells) the starved interior is *not* at rest: the
growing rim compacts it inwards at 0.02–0.09 µm/h (coherently, over 0.1 h as over 0.01 h), and
only 1% of the cells move slower than 0.01 µm/h; at most 100 cells rest (rest_speed 1e-2), so
resting saves nothing there. Its cost is the stiffness bound (264 of 277 sub-steps per 0.01 h,
set by interior contacts of up to 0.45 µm overlap).

Neighbour list
--------------
Inside :func:`relax` a Verlet list of pairs whose axis distance is below ``d0 + skin`` is built
from a periodic cell list (cutoff ``max(l) + d0 + skin``). Any point of an axis moves by at most
``|Δr| + (l/2)|Δθ|`` since the last build, so an axis distance changes by at most the sum of two
such bounds; the list is rebuilt when the two largest bounds add up to more than ``skin``. Lengths
do not change inside :func:`relax`. At every rebuild the working copies of the cells are
counting-sorted by bin, so that neighbours are close in memory whatever the storage order of the
state (daughters are appended at the end); the result is written back in the caller's order. The
whole sub-step loop runs inside one numba function and allocates nothing per sub-step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

from .forces import (
    _pair_forces,
    contact_forces_reference,
    contact_stiffness_reference,
)
from .geometry import closest_offset, min_image_wrapped, segment_closest_reference
from .neighbours import _bin_sort, _sorted_pairs, brute_force_pairs
from .params import CellParams
from .state import Box, CellState

__all__ = [
    "RelaxInfo",
    "RestState",
    "choose_dt",
    "relax",
    "relax_reference",
    "velocities",
]


@dataclass(frozen=True)
class RelaxInfo:
    """Diagnostics of a :func:`relax` call.

    Attributes
    ----------
    t : float
        Time integrated (h); equals ``t_span`` unless ``max_steps`` stopped the run.
    n_steps : int
        Number of sub-steps (force evaluations).
    n_rebuilds : int
        Number of neighbour-list builds (including the first).
    max_overlap : float
        Largest overlap h (µm) seen at any sub-step.
    final_overlap : float
        Largest overlap h (µm) at the last force evaluation.
    dt_min, dt_max : float
        Smallest and largest sub-step (h).
    limits : tuple of int
        How many sub-steps were set by each bound: (end of the span, centre displacement,
        tip rotation, stiffness).
    resting : int
        Cells held at rest in the accepted call (with ``rest``).
    redos : int
        Calls redone because a resting cell went over its budget; ``redo_steps`` sub-steps were
        spent in them, on top of ``n_steps``.
    """

    t: float
    n_steps: int
    n_rebuilds: int
    max_overlap: float
    final_overlap: float
    dt_min: float
    dt_max: float
    limits: tuple[int, int, int, int] = (0, 0, 0, 0)
    resting: int = 0
    redos: int = 0
    redo_steps: int = 0


@dataclass
class RestState:
    """What resting cells carry from one :func:`relax` call to the next (module docstring).

    Attributes
    ----------
    budget : ndarray of float64, shape (n,)
        Motion (µm) each cell may still leave out by resting; starts at ``rest_lag d0``.
    speed : ndarray of float64, shape (n,)
        Each cell's speed (µm/h): centre displacement plus cap-tip displacement by rotation over
        the last call in which it was integrated, divided by that call's span; ``inf`` before
        it was first measured.
    """

    budget: np.ndarray
    speed: np.ndarray

    @classmethod
    def fresh(cls, n: int, params: CellParams) -> RestState:
        """Full budgets ``params.rest_lag d0`` and unmeasured speeds for ``n`` cells."""
        return cls(np.full(int(n), params.rest_lag * params.d0), np.full(int(n), np.inf))

    def divided(self, mothers: np.ndarray) -> None:
        """Follow :func:`particles.divide`: the slots ``mothers`` (ascending) now hold first
        daughters and their second daughters were appended in that order. A daughter inherits
        its mother's budget (its position carries the mother's error); its speed is unmeasured.
        """
        mothers = np.asarray(mothers, np.int64)
        self.budget = np.concatenate([self.budget, self.budget[mothers]])
        self.speed[mothers] = np.inf
        self.speed = np.concatenate([self.speed, np.full(mothers.size, np.inf)])


def velocities(
    fx, fy, tau, length, params: CellParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Overdamped velocities ``v = F/(ζ l_eff)``, ``ω = 12 τ/(ζ l_eff³)``, ``l_eff = max(l, d0)``.

    Returns ``(vx, vy, omega)`` in µm/h and rad/h.
    """
    le = np.maximum(np.asarray(length, np.float64), params.d0)
    zl = params.zeta * le
    return np.asarray(fx) / zl, np.asarray(fy) / zl, 12.0 * np.asarray(tau) / (zl * le * le)


def choose_dt(vx, vy, omega, length, lam, params: CellParams, t_remaining: float) -> float:
    """Adaptive sub-step (h): the minimum of ``t_remaining`` and the three bounds above.

    Parameters
    ----------
    vx, vy, omega : ndarray
        Velocities (µm/h) and angular velocities (rad/h).
    length : ndarray
        Cylinder lengths (µm).
    lam : ndarray
        Stiffness bounds Λ (1/h) per cell (:func:`particles.forces.contact_stiffness`).
    params : CellParams
    t_remaining : float
        Time left in the span (h).
    """
    dt = float(t_remaining)
    step = params.max_move * params.d0
    v = np.sqrt(np.asarray(vx) ** 2 + np.asarray(vy) ** 2)
    if v.size:
        vmax = float(v.max())
        wmax = float((np.abs(omega) * (0.5 * np.asarray(length) + params.r0)).max())
        lmax = float(np.max(lam))
        if vmax > 0 and step / vmax < dt:
            dt = step / vmax
        if wmax > 0 and step / wmax < dt:
            dt = step / wmax
        if lmax > 0 and params.safety / lmax < dt:
            dt = params.safety / lmax
    return dt


#: growth factor per sub-step of the rotation bound of a cell in chatter (halved at each flip)
CAP_GROWTH = 1.2

#: redos of a call that wake only the cells over budget; the next one integrates every cell
MAX_REDOS = 3

#: a quiet cell rests only while its budget also covers this many calls' worth of quiet motion
#: (``rest_speed t_span``) of its neighbours, which it is charged at the end of the call
REST_RESERVE = 4.0


@numba.njit(cache=True, inline="always")
def _wrap(v, L):
    """Map a coordinate into [0, L) (a value that rounds to L maps to 0)."""
    if v < 0.0 or v >= L:
        v -= L * np.floor(v / L)
        if v >= L:
            v = 0.0
    return v


@numba.njit(cache=True)
def _rebuild(
    wx, wy, wth, ux, uy, half, ileff, wheld, wprev, lastd, cap, track, perm, tmp, itmp, Lx, Ly,
    cutoff, d0, skin, pi, pj,
):  # fmt: skip
    """Sort the working arrays by bin (memory locality) and build the Verlet list on them.

    ``track`` is a 2D array of further per-cell columns (``track[k]``) sorted along. Pairs of two
    held cells (``wheld`` > 0 both), which cannot move each other, are dropped.
    """
    n = wx.size
    nbx = max(1, int(np.floor(Lx / cutoff)))
    nby = max(1, int(np.floor(Ly / cutoff)))
    start, order = _bin_sort(wx, wy, n, Lx, Ly, nbx, nby)
    for k in range(track.shape[0]):
        col = track[k]
        for a in range(n):
            tmp[a] = col[order[a]]
        col[:] = tmp
    for arr in (wx, wy, wth, ux, uy, half, ileff, wheld, wprev, lastd, cap):
        for a in range(n):
            tmp[a] = arr[order[a]]
        arr[:] = tmp
    for a in range(n):
        itmp[a] = perm[order[a]]
    perm[:] = itmp
    pi, pj, npairs = _sorted_pairs(
        wx, wy, ux, uy, half, Lx, Ly, nbx, nby, start, cutoff, d0, skin, True, pi, pj
    )
    kept = 0
    for k in range(npairs):
        if wheld[pi[k]] == 0.0 or wheld[pj[k]] == 0.0:
            pi[kept] = pi[k]
            pj[kept] = pj[k]
            kept += 1
    return pi, pj, kept


@numba.njit(cache=True)
def _moving(wheld, act, idle):
    """Split the cells into those that move (``act``) and held ones (``idle``), each in order;
    return their numbers."""
    m = 0
    k = 0
    for i in range(wheld.size):
        if wheld[i] == 0.0:
            act[m] = i
            m += 1
        else:
            idle[k] = i
            k += 1
    return m, k


#: rows of the ``track`` array of the kernel (per-cell columns sorted along with the cells)
_BUDGET, _GROWN, _WAKE, _REST, _TX, _TY, _TTH, _SPEED = range(8)


@numba.njit(cache=True)
def _decide_rest(wheld, track, pi, pj, npairs, t_span, perm, rest_speed):
    """Choose the cells held at rest for this call (see "Resting cells"); mark them in ``wheld``.

    Drops the pairs of two held cells and returns ``(npairs, n_rest, hold_a, hold_b)``: the
    (original) indices of every pair of a resting cell and an integrated one, for the check at
    the end of the call.
    """
    n = wheld.size
    quiet = np.zeros(n, dtype=np.int8)
    allowed = rest_speed * t_span
    for i in range(n):
        if wheld[i] > 0.0:
            quiet[i] = 1  # held by the caller: never moves, never charged
            continue
        if track[_WAKE, i] > 0.0:
            continue
        lag = track[_SPEED, i] * t_span + 0.5 * track[_GROWN, i]
        if lag <= allowed and lag + REST_RESERVE * allowed <= track[_BUDGET, i]:
            quiet[i] = 1
    near = np.zeros(n, dtype=np.int8)  # has a neighbour that is not quiet
    for k in range(npairs):
        a = pi[k]
        b = pj[k]
        if quiet[a] == 0:
            near[b] = 1
        if quiet[b] == 0:
            near[a] = 1
    n_rest = 0
    for i in range(n):
        if quiet[i] == 1 and near[i] == 0 and wheld[i] == 0.0:
            track[_REST, i] = 1.0
            wheld[i] = 1.0
            n_rest += 1
    n_link = 0
    for k in range(npairs):
        if (track[_REST, pi[k]] > 0.0) != (track[_REST, pj[k]] > 0.0):
            n_link += 1
    hold_a = np.empty(n_link, dtype=np.int64)
    hold_b = np.empty(n_link, dtype=np.int64)
    kept = 0
    m = 0
    for k in range(npairs):
        a = pi[k]
        b = pj[k]
        ra = track[_REST, a] > 0.0
        rb = track[_REST, b] > 0.0
        if ra != rb:
            # resting cell first; the other one is integrated unless the caller holds it
            hold_a[m] = perm[a] if ra else perm[b]
            hold_b[m] = perm[b] if ra else perm[a]
            m += 1
        if wheld[a] == 0.0 or wheld[b] == 0.0:
            pi[kept] = a
            pj[kept] = b
            kept += 1
    return kept, n_rest, hold_a, hold_b


@numba.njit(cache=True)
def _relax_kernel(
    x, y, theta, length, held, n, Lx, Ly, d0, E, zeta, max_move, safety, skin, t_span, max_steps,
    budget, speed, grown, wake, fail, rest_speed,
):  # fmt: skip
    """Integrate the overdamped mechanics of cells ``0..n-1`` in place (see module docstring).

    Cells with ``held > 0`` do not move (they push the others). Works on bin-sorted copies
    (re-sorted at every neighbour-list rebuild) and writes the result back in the original
    order. With ``budget`` of size n ("Resting cells"), quiet cells are held too and charged,
    ``wake`` forces cells to be integrated, and a call whose check fails sets ``fail`` on the
    failing cells and leaves ``x, y, theta, budget`` untouched. Returns ``(t, n_steps,
    n_rebuilds, max_overlap, final_overlap, dt_min, dt_max, limits, n_rest, status)`` with
    status 0 (accepted) or 1 (a resting cell over its budget).
    """
    r0 = 0.5 * d0
    step = max_move * d0
    izeta = 1.0 / zeta
    rest = budget.size == n and n > 0
    wx = np.empty(n)
    wy = np.empty(n)
    wth = np.empty(n)
    ux = np.empty(n)
    uy = np.empty(n)
    half = np.empty(n)
    ileff = np.empty(n)
    perm = np.empty(n, dtype=np.int64)
    tmp = np.empty(n)
    itmp = np.empty(n, dtype=np.int64)
    fx = np.zeros(n)
    fy = np.zeros(n)
    tau = np.zeros(n)
    lam = np.zeros(n)
    ax = np.zeros(n)
    ay = np.zeros(n)
    ath = np.zeros(n)
    wheld = np.empty(n)
    wprev = np.zeros(n)  # ω at the previous sub-step (rad/h)
    lastd = np.zeros(n)  # |Δθ| taken at the previous sub-step (rad)
    cap = np.full(n, -1.0)  # bound on |Δθ| per sub-step of a cell in chatter (-1: none)
    track = np.zeros((8 if rest else 0, n))
    lmax = 0.0
    for i in range(n):
        wheld[i] = held[i]
        wx[i] = _wrap(x[i], Lx)
        wy[i] = _wrap(y[i], Ly)
        wth[i] = theta[i]
        ux[i] = np.cos(theta[i])
        uy[i] = np.sin(theta[i])
        half[i] = 0.5 * length[i]
        ileff[i] = 1.0 / max(length[i], d0)
        perm[i] = i
        if length[i] > lmax:
            lmax = length[i]
        if rest:
            track[_BUDGET, i] = budget[i]
            track[_GROWN, i] = grown[i]
            track[_WAKE, i] = wake[i]
            track[_SPEED, i] = speed[i]
    cutoff = lmax + d0 + skin
    pi = np.empty(max(16, 4 * n), dtype=np.int64)
    pj = np.empty(max(16, 4 * n), dtype=np.int64)
    pi, pj, npairs = _rebuild(
        wx, wy, wth, ux, uy, half, ileff, wheld, wprev, lastd, cap, track, perm, tmp, itmp, Lx,
        Ly, cutoff, d0, skin, pi, pj,
    )  # fmt: skip
    n_rebuilds = 1
    t = 0.0
    n_steps = 0
    hmax_all = 0.0
    hmax = 0.0
    dt_min = np.inf
    dt_max = 0.0
    limits = np.zeros(4, dtype=np.int64)
    n_rest = 0
    act = np.empty(n, dtype=np.int64)  # the cells that move (not held), in working order
    idle = np.empty(n, dtype=np.int64)  # the held ones
    n_act = -1  # -1: to be collected
    n_idle = 0
    hold_a = np.empty(0, dtype=np.int64)
    hold_b = np.empty(0, dtype=np.int64)
    if rest:
        npairs, n_rest, hold_a, hold_b = _decide_rest(
            wheld, track, pi, pj, npairs, t_span, perm, rest_speed
        )
    while t < t_span and n_steps < max_steps:
        hmax, nc = _pair_forces(
            wx, wy, ux, uy, half, ileff, pi, pj, npairs, Lx, Ly, d0, E, zeta, fx, fy, tau, lam, True
        )
        n_steps += 1
        if hmax > hmax_all:
            hmax_all = hmax
        remaining = t_span - t
        if nc == 0:
            # nothing touches: nothing moves for the rest of the span
            dt_min = min(dt_min, remaining)
            dt_max = max(dt_max, remaining)
            limits[0] += 1
            t = t_span
            break
        if n_act < 0:
            n_act, n_idle = _moving(wheld, act, idle)
        for q in range(n_idle):  # held cells collected forces from their moving neighbours
            i = idle[q]
            fx[i] = 0.0
            fy[i] = 0.0
            tau[i] = 0.0
            lam[i] = 0.0
        vmax2 = 0.0
        wmax = 0.0
        lammax = 0.0
        for q in range(n_act):
            i = act[q]
            il = ileff[i]
            mob = izeta * il  # 1/(ζ l)
            vx = fx[i] * mob
            vy = fy[i] * mob
            w = 12.0 * tau[i] * mob * il * il
            fx[i] = vx
            fy[i] = vy
            tau[i] = w
            v2 = vx * vx + vy * vy
            if v2 > vmax2:
                vmax2 = v2
            tip = half[i] + r0
            if w * wprev[i] < 0.0:
                # the torque reversed: the last rotation passed a switching point of the
                # contact torque; bracket it (halve the allowed rotation)
                if cap[i] < 0.0 or lastd[i] < cap[i]:
                    cap[i] = 0.5 * lastd[i]
                else:
                    cap[i] *= 0.5
            elif cap[i] >= 0.0:
                cap[i] *= CAP_GROWTH
                if cap[i] * tip >= step:
                    cap[i] = -1.0  # out of chatter
            if cap[i] < 0.0:
                wt = abs(w) * tip
                if wt > wmax:
                    wmax = wt
            wprev[i] = w
            if lam[i] > lammax:
                lammax = lam[i]
            lam[i] = 0.0
        dt = remaining
        which = 0
        vmax = np.sqrt(vmax2)
        if vmax > 0.0 and step / vmax < dt:
            dt = step / vmax
            which = 1
        if wmax > 0.0 and step / wmax < dt:
            dt = step / wmax
            which = 2
        if lammax > 0.0 and safety / lammax < dt:
            dt = safety / lammax
            which = 3
        limits[which] += 1
        last = dt >= remaining
        if dt < dt_min:
            dt_min = dt
        if dt > dt_max:
            dt_max = dt
        m1 = 0.0
        m2 = 0.0
        for q in range(n_act):
            i = act[q]
            vx = fx[i]
            vy = fy[i]
            w = tau[i]
            fx[i] = 0.0
            fy[i] = 0.0
            tau[i] = 0.0
            if vx != 0.0 or vy != 0.0 or w != 0.0:
                ddx = vx * dt
                ddy = vy * dt
                wx[i] = _wrap(wx[i] + ddx, Lx)
                wy[i] = _wrap(wy[i] + ddy, Ly)
                if w != 0.0:
                    dth = w * dt
                    if cap[i] >= 0.0 and abs(dth) > cap[i]:
                        dth = cap[i] if dth > 0.0 else -cap[i]
                    lastd[i] = abs(dth)
                    th = wth[i] + dth
                    wth[i] = th
                    ux[i] = np.cos(th)
                    uy[i] = np.sin(th)
                    ath[i] += dth
                    if rest:
                        track[_TTH, i] += dth
                ax[i] += ddx
                ay[i] += ddy
                if rest:
                    track[_TX, i] += ddx
                    track[_TY, i] += ddy
            disp = np.sqrt(ax[i] * ax[i] + ay[i] * ay[i]) + half[i] * abs(ath[i])
            if disp > m1:
                m2 = m1
                m1 = disp
            elif disp > m2:
                m2 = disp
        if last:
            t = t_span
        else:
            t += dt
        if m1 + m2 > skin and t < t_span and n_steps < max_steps:
            pi, pj, npairs = _rebuild(
                wx, wy, wth, ux, uy, half, ileff, wheld, wprev, lastd, cap, track, perm, tmp,
                itmp, Lx, Ly, cutoff, d0, skin, pi, pj,
            )  # fmt: skip
            n_rebuilds += 1
            n_act = -1  # the cells were re-sorted
            for i in range(n):
                ax[i] = 0.0
                ay[i] = 0.0
                ath[i] = 0.0
    status = 0
    if rest:
        if n_rest > 0:
            new_a, new_b = _new_contacts(
                wx, wy, ux, uy, half, pi, pj, npairs, track, wheld, perm, x, y, theta, Lx, Ly,
                d0, skin,
            )  # fmt: skip
            hold_a = np.concatenate((hold_a, new_a))
            hold_b = np.concatenate((hold_b, new_b))
        status = _charge_rest(track, half, r0, perm, hold_a, hold_b, t, wheld, fail)
        if status != 0:
            return t, n_steps, n_rebuilds, hmax_all, hmax, 0.0, 0.0, limits, n_rest, status
        for a in range(n):
            budget[perm[a]] = track[_BUDGET, a]
            speed[perm[a]] = track[_SPEED, a]
    for a in range(n):
        i = perm[a]
        x[i] = wx[a]
        y[i] = wy[a]
        theta[i] = wth[a]
    if dt_min == np.inf:
        dt_min = 0.0
    return t, n_steps, n_rebuilds, hmax_all, hmax, dt_min, dt_max, limits, n_rest, status


@numba.njit(cache=True)
def _new_contacts(
    wx, wy, ux, uy, half, pi, pj, npairs, track, wheld, perm, x, y, theta, Lx, Ly, d0, skin
):
    """Pairs of a resting and an integrated cell that touch at the end of the call but were not
    neighbours (axis distance ``d0 + skin``) at its start; original indices, resting cell first.
    """
    hx = 0.5 * Lx
    hy = 0.5 * Ly
    out_a = np.empty(npairs, dtype=np.int64)
    out_b = np.empty(npairs, dtype=np.int64)
    m = 0
    far2 = (d0 + skin) * (d0 + skin)
    for k in range(npairs):
        a = pi[k]
        b = pj[k]
        ra = track[_REST, a] > 0.0
        if ra == (track[_REST, b] > 0.0):
            continue
        if not ra:
            a, b = b, a
        if wheld[b] > 0.0:  # held by the caller: it never moves
            continue
        dx0 = min_image_wrapped(wx[a] - wx[b], Lx, hx)
        dy0 = min_image_wrapped(wy[a] - wy[b], Ly, hy)
        r2 = closest_offset(dx0, dy0, ux[a], uy[a], half[a], ux[b], uy[b], half[b])[4]
        if r2 >= d0 * d0:
            continue
        ia = perm[a]
        ib = perm[b]
        dx0 = min_image_wrapped(_wrap(x[ia], Lx) - _wrap(x[ib], Lx), Lx, hx)
        dy0 = min_image_wrapped(_wrap(y[ia], Ly) - _wrap(y[ib], Ly), Ly, hy)
        r2 = closest_offset(
            dx0, dy0, np.cos(theta[ia]), np.sin(theta[ia]), half[a],
            np.cos(theta[ib]), np.sin(theta[ib]), half[b],
        )[4]  # fmt: skip
        if r2 >= far2:
            out_a[m] = ia
            out_b[m] = ib
            m += 1
    return out_a[:m], out_b[:m]


@numba.njit(cache=True)
def _charge_rest(track, half, r0, perm, hold_a, hold_b, t, wheld, fail):
    """The check at the end of a call with resting cells ("Resting cells"); returns the status.

    Measures the speed of every integrated cell (its displacement over the call / t) and charges
    every resting cell ``speed t + grown/2 + Σ`` (displacement of its linked integrated cells over
    the call) against its budget. Status 1 marks the cells over budget in ``fail``; the kernel
    then writes nothing back, so the budgets and speeds in ``track`` count only when it is 0.
    """
    n = half.size
    inv = np.empty(n, dtype=np.int64)
    disp = np.zeros(n)
    for a in range(n):
        inv[perm[a]] = a
        if track[_REST, a] == 0.0 and wheld[a] == 0.0:
            d = np.sqrt(track[_TX, a] ** 2 + track[_TY, a] ** 2)
            d += (half[a] + r0) * abs(track[_TTH, a])
            disp[a] = d
            if t > 0.0:
                track[_SPEED, a] = d / t  # measured over this call (resting cells keep theirs)
    charge = np.zeros(n)
    for a in range(n):
        if track[_REST, a] > 0.0:
            charge[a] = track[_SPEED, a] * t + 0.5 * track[_GROWN, a]
    for m in range(hold_a.size):
        charge[inv[hold_a[m]]] += disp[inv[hold_b[m]]]
    status = 0
    for a in range(n):
        if track[_REST, a] > 0.0 and charge[a] > track[_BUDGET, a]:
            fail[perm[a]] = 1.0
            status = 1
    if status == 0:
        for a in range(n):
            if track[_REST, a] > 0.0:
                track[_BUDGET, a] -= charge[a]
    return status


def _check_box(state: CellState, params: CellParams, box: Box) -> float:
    lmax = float(state.length.max()) if state.n else 0.0
    need = 2.0 * (lmax + params.d0)
    if min(box.Lx, box.Ly) < need:
        raise ValueError(
            f"box {box.Lx} x {box.Ly} too small for rods of length {lmax}: minimum image needs "
            f"L >= 2 (l + d0) = {need}"
        )
    # the Verlet cutoff must also satisfy L >= 2 cutoff
    return max(0.0, min(params.skin, 0.5 * min(box.Lx, box.Ly) - lmax - params.d0))


def relax(
    state: CellState,
    params: CellParams,
    box: Box,
    t_span: float,
    *,
    max_steps: int | None = None,
    held: np.ndarray | None = None,
    rest: RestState | None = None,
    grown: np.ndarray | None = None,
) -> tuple[CellState, RelaxInfo]:
    """Integrate the overdamped mechanics over ``t_span`` hours by adaptive Euler sub-steps.

    Parameters
    ----------
    state : CellState
        Cells; donated (updated in place and returned).
    params : CellParams
        Uses ``d0, E, zeta, max_move, safety, skin``.
    box : Box
        Periodic box; needs ``min(Lx, Ly) >= 2 (max l + d0)`` so that the minimum image is the
        only image in contact.
    t_span : float
        Time to integrate (h), >= 0.
    max_steps : int, optional
        Stop after this many sub-steps even if ``t_span`` is not reached (``info.t`` tells).
    held : ndarray of bool, optional
        Cells held in place (walls, obstacles, fixtures in tests): they push the others but do not
        move; pairs of two held cells are not evaluated. Default: none.
    rest : RestState, optional
        Turns on resting cells (module docstring, "Resting cells"): quiet cells are held and
        charged what they would have moved against their budgets; updated in place. Start with
        :meth:`RestState.fresh`. Default: every cell is integrated.
    grown : ndarray of float64, optional
        With ``rest``: each cell's length change (µm) since the last call; ``inf`` for a cell
        that was just born. Default zeros.

    Returns
    -------
    state : CellState
        The same object, positions (wrapped into the box) and orientations updated.
    info : RelaxInfo
        Number of sub-steps and rebuilds, overlaps, step sizes, resting cells.
    """
    if not t_span >= 0:
        raise ValueError(f"t_span must be >= 0, got {t_span}")
    ms = np.iinfo(np.int64).max if max_steps is None else int(max_steps)
    n = state.n
    hold = _check_held(held, n)
    budget, speed, grown = _check_rest(rest, grown, n)
    if n == 0 or t_span == 0 or ms <= 0:
        return state, RelaxInfo(0.0, 0, 0, 0.0, 0.0, 0.0, 0.0)
    skin = _check_box(state, params, box)

    def attempt(wake, fail):
        out = _relax_kernel(
            state._x, state._y, state._theta, state._length, hold, n, box.Lx, box.Ly,
            params.d0, params.E, params.zeta, params.max_move, params.safety, skin,
            float(t_span), ms, budget, speed, grown, wake, fail, params.rest_speed,
        )  # fmt: skip
        t, n_steps, n_rebuilds, hmax_all, hmax, dt_min, dt_max, limits, n_rest, status = out
        info = RelaxInfo(
            float(t), int(n_steps), int(n_rebuilds), float(hmax_all), float(hmax),
            float(dt_min), float(dt_max), tuple(int(v) for v in limits), int(n_rest),
        )  # fmt: skip
        return int(status), info

    return state, _until_accepted(attempt, budget.size)


def _until_accepted(attempt, n: int) -> RelaxInfo:
    """Run ``attempt(wake, fail) -> (status, info)`` until a call is accepted (status 0).

    Status 1 (a resting cell over its budget, marked in ``fail``) wakes those cells, up to
    :data:`MAX_REDOS` times; then every cell is integrated. Returns the accepted call's info
    with the redos counted.
    """
    wake = np.zeros(n)
    fail = np.zeros(n)
    redos = redo_steps = 0
    while True:
        status, info = attempt(wake, fail)
        if status == 0:
            return replace(info, redos=redos, redo_steps=redo_steps)
        redos += 1
        redo_steps += info.n_steps
        if redos < MAX_REDOS:
            wake[fail > 0] = 1.0
            fail[:] = 0.0
        else:
            wake[:] = 1.0


def _check_rest(rest, grown, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(budget, speed, grown)`` as the kernel takes them (empty: every cell integrated)."""
    if rest is None:
        if grown is not None:
            raise ValueError("grown is given without rest")
        return np.zeros(0), np.zeros(0), np.zeros(0)
    for name in ("budget", "speed"):
        a = getattr(rest, name)
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (n,)):
            raise ValueError(f"rest.{name} must be a float64 array of shape ({n},)")
    g = np.zeros(n) if grown is None else np.asarray(grown, np.float64)
    if g.shape != (n,) or np.any(g < 0) or np.any(np.isnan(g)):
        raise ValueError(f"grown must be a non-negative array of shape ({n},)")
    return rest.budget, rest.speed, g


def _check_held(held, n: int) -> np.ndarray:
    """``held`` as a float64 array of 0/1 (zeros when None)."""
    if held is None:
        return np.zeros(n)
    h = np.asarray(held)
    if h.shape != (n,) or h.dtype != bool:
        raise ValueError(f"held must be a boolean array of shape ({n},), got {h.dtype} {h.shape}")
    return h.astype(np.float64)


def relax_reference(
    state: CellState,
    params: CellParams,
    box: Box,
    t_span: float,
    *,
    max_steps: int | None = None,
    held: np.ndarray | None = None,
    rest: RestState | None = None,
    grown: np.ndarray | None = None,
) -> tuple[CellState, RelaxInfo]:
    """Plain numpy reference of :func:`relax` (brute-force pairs every sub-step, no Verlet list).

    Same step rule, update, ``held`` semantics and resting cells (``rest``, ``grown``); for
    testing on small colonies. Donates ``state`` like :func:`relax`.
    """
    ms = np.iinfo(np.int64).max if max_steps is None else int(max_steps)
    n = state.n
    user = _check_held(held, n) > 0
    budget, speed, grown = _check_rest(rest, grown, n)
    if n == 0 or t_span == 0 or ms <= 0:
        return state, RelaxInfo(0.0, 0, 0, 0.0, 0.0, 0.0, 0.0)
    skin = _check_box(state, params, box)
    state.x[:], state.y[:] = box.wrap(state.x, state.y)
    if budget.size == 0:
        return state, _relax_reference_loop(state, params, box, t_span, ms, user)
    start = state.copy()

    def attempt(wake, fail):
        trial = start.copy()
        resting, links = _rest_reference(trial, params, box, skin, t_span, user, wake, rest, grown)
        info = _relax_reference_loop(trial, params, box, t_span, ms, user | resting)
        info = replace(info, resting=int(resting.sum()))
        dx, dy = box.min_image(trial.x - start.x, trial.y - start.y)
        disp = np.hypot(dx, dy) + (0.5 * start.length + params.r0) * np.abs(
            trial.theta - start.theta
        )
        disp = np.where(user | resting, 0.0, disp)
        charge = np.where(resting, speed * info.t + 0.5 * grown, 0.0)
        np.add.at(charge, links[0], disp[links[1]])
        new_a, new_b = _new_contacts_reference(start, trial, params, box, skin, user, resting)
        np.add.at(charge, new_a, disp[new_b])
        over = resting & (charge > budget)
        status = 1 if over.any() else 0
        fail[:] = over
        if status == 0:
            budget[resting] -= charge[resting]
            measured = ~(user | resting)
            if info.t > 0:
                speed[measured] = disp[measured] / info.t
            state.x[:], state.y[:], state.theta[:] = trial.x, trial.y, trial.theta
        return status, info

    return state, _until_accepted(attempt, n)


def _rest_reference(state, params, box, skin, t_span, user, wake, rest, grown):
    """Numpy version of the kernel's choice of resting cells (module docstring).

    Returns ``(resting, links)``: the resting cells and the pairs ``(resting, other)`` of
    neighbours (axis distance below ``d0 + skin``).
    """
    x, y, th, ln = state.x, state.y, state.theta, state.length
    d0 = params.d0
    i, j = brute_force_pairs(x, y, box, float(ln.max()) + d0 + skin)
    keep = ~(user[i] & user[j])
    i, j = i[keep], j[keep]
    r = segment_closest_reference(
        x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], box.Lx, box.Ly
    )[4]
    near = r < d0 + skin
    i, j = i[near], j[near]
    lag = rest.speed * t_span + 0.5 * grown
    allowed = params.rest_speed * t_span
    quiet = user | ((wake == 0) & (lag <= allowed) & (lag + REST_RESERVE * allowed <= rest.budget))
    loud = np.zeros(state.n, bool)
    loud[j[~quiet[i]]] = True
    loud[i[~quiet[j]]] = True
    resting = quiet & ~loud & ~user
    cross = resting[i] != resting[j]
    a = np.where(resting[i], i, j)[cross]
    b = np.where(resting[i], j, i)[cross]
    return resting, (a, b)


def _new_contacts_reference(start, end, params, box, skin, user, resting):
    """Numpy version of the kernel's ``_new_contacts``: (resting, integrated) pairs that touch
    at the end but were not neighbours at the start."""
    d0 = params.d0
    x, y, th, ln = end.x, end.y, end.theta, end.length
    i, j = brute_force_pairs(x, y, box, float(ln.max()) + d0)
    one = (resting[i] != resting[j]) & ~user[i] & ~user[j]
    i, j = i[one], j[one]
    a, b = np.where(resting[i], i, j), np.where(resting[i], j, i)
    r_end = segment_closest_reference(
        x[a], y[a], th[a], ln[a], x[b], y[b], th[b], ln[b], box.Lx, box.Ly
    )[4]
    x0, y0, th0 = start.x, start.y, start.theta
    r_start = segment_closest_reference(
        x0[a], y0[a], th0[a], ln[a], x0[b], y0[b], th0[b], ln[b], box.Lx, box.Ly
    )[4]
    new = (r_end < d0) & (r_start >= d0 + skin)
    return a[new], b[new]


def _relax_reference_loop(state, params, box, t_span, ms, held) -> RelaxInfo:
    """The sub-step loop of :func:`relax_reference` with the cells ``held`` in place."""
    d0, E = params.d0, params.E
    cutoff = float(state.length.max()) + d0
    state.x[:], state.y[:] = box.wrap(state.x, state.y)
    t, n_steps, hmax_all, hmax = 0.0, 0, 0.0, 0.0
    dts = []
    n = state.n
    wprev, lastd, cap = np.zeros(n), np.zeros(n), np.full(n, -1.0)
    while t < t_span and n_steps < ms:
        x, y, th, ln = state.x, state.y, state.theta, state.length
        i, j = brute_force_pairs(x, y, box, cutoff)
        keep = ~(held[i] & held[j])
        i, j = i[keep], j[keep]
        fx, fy, tau = contact_forces_reference(x, y, th, ln, i, j, box, d0, E)
        lam = contact_stiffness_reference(x, y, th, ln, i, j, box, d0, E, params.zeta)
        r = segment_closest_reference(
            x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], box.Lx, box.Ly
        )[4]
        h = d0 - r
        n_steps += 1
        remaining = t_span - t
        if not np.any(h > 0):
            hmax = 0.0
            dts.append(remaining)
            t = t_span
            break
        hmax = float(h.max())
        hmax_all = max(hmax_all, hmax)
        vx, vy, w = velocities(fx, fy, tau, ln, params)
        vx, vy, w = (np.where(held, 0.0, a) for a in (vx, vy, w))
        lam = np.where(held, 0.0, lam)
        # chatter bracketing (see the module docstring)
        tip = 0.5 * ln + params.r0
        flip = w * wprev < 0
        cap = np.where(
            flip,
            np.where((cap < 0) | (lastd < cap), 0.5 * lastd, 0.5 * cap),
            np.where(cap >= 0, cap * CAP_GROWTH, cap),
        )
        cap = np.where(~flip & (cap >= 0) & (cap * tip >= params.max_move * params.d0), -1.0, cap)
        wprev = np.where(held, wprev, w)
        dt = choose_dt(vx, vy, np.where(cap < 0, w, 0.0), ln, lam, params, remaining)
        dts.append(dt)
        dth = w * dt
        dth = np.where((cap >= 0) & (np.abs(dth) > cap), np.copysign(cap, dth), dth)
        lastd = np.where(w != 0, np.abs(dth), lastd)
        moving = (vx != 0) | (vy != 0) | (w != 0)
        xn, yn = box.wrap(x + vx * dt, y + vy * dt)
        state.x[:] = np.where(moving, xn, x)
        state.y[:] = np.where(moving, yn, y)
        state.theta[:] = th + dth
        t = t_span if dt >= remaining else t + dt
    return RelaxInfo(float(t), n_steps, n_steps, hmax_all, hmax, float(min(dts)), float(max(dts)))
