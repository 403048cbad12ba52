r"""Overdamped mechanics: an error-controlled, stabilised explicit step (RKC2).

Equations of motion (paper Eqs. 2.2–2.3), for each cell with total contact force F and torque τ
(:mod:`particles.forces`):

    dr/dt = F / (ζ l),        dθ/dt = ω = 12 τ / (ζ l³)          (µm/h, rad/h)

with ζ the friction per unit length (Pa·h) and l the cylinder length. To keep the mobility finite
for very short rods we use the guarded length ``l_eff = max(l, d0)`` in both equations (a rod
shorter than its diameter is dragged like a rod of length d0). With the paper's parameters every
cell has ``l >= l_d = d0``, so the guard never changes the paper's dynamics.

Why a Runge–Kutta–Chebyshev step
--------------------------------
The dynamics is a gradient flow in the mobility metric, ``dq/dt = -M ∇U(q)`` with the Hertz
energy ``U = Σ (2/5) E d0^{1/2} h^{5/2}``. Linearised, ``dq/dt = -M K q`` with
``K = Σ_c k_c g_c g_cᵀ`` (``k_c = dF/dh``, ``g_c = ∂h_c/∂q``), and MK is similar to the symmetric
positive semi-definite ``M^{1/2} K M^{1/2}``: its spectrum is real and non-negative. Its spectral
radius is at most ``ρ = max_i Λ_i`` with ``Λ_i = Σ_{c∋i} k_c (μ_i + μ_j)`` (Cauchy–Schwarz on
each contact term, ``μ`` the normal mobility of the contact point, translation plus rotation;
:mod:`particles.forces`). In a grown colony ``ρ`` is set by the most compressed interior contacts
and is far above the rates at which the colony actually moves: explicit Euler must take
``dt <= 1/ρ`` whatever the accuracy needs (it spent 98% of its sub-steps on that bound).

For a real spectrum the stabilised explicit Runge–Kutta–Chebyshev method of second order (RKC2,
Sommeijer, Shampine & Verwer 1998, damping ε = 2/13) with s stages is stable on
``[-β(s), 0]``, ``β(s) ≈ 0.653 (s² - 1)``: one step of length ``dt`` needs only
``s = 1 + ⌊(1 + 1.54 dt ρ')^{1/2}⌋`` force evaluations (``ρ' = RHO_MARGIN ρ``), against
``dt ρ`` Euler sub-steps. It uses nothing but the force kernel (the list of contacts, the
closest points, the torque switches all stay as they are), it is second order, and it carries an
embedded error estimate for free. A linearly implicit (backward) Euler step solved by CG over
the contact list would need the Jacobian of the contact geometry, would be first order, and its
CG iterations grow like ``(dt ρ)^{1/2}`` too (the condition number of ``1 + dt MK``), so it
would not beat RKC2 in force-like passes over the pairs. The step is therefore RKC2 with:

* **stages** (displacements ``D_j = Y_j - Y_0`` from the start of the step, so that periodic
  wrapping never enters the recurrence): ``D_0 = 0``, ``D_1 = μ̃_1 dt F_0``,
  ``D_j = μ_j D_{j-1} + ν_j D_{j-2} + μ̃_j dt (F(Y_{j-1}) - a_{j-1} F_0)`` (``F`` the velocities,
  coefficients from the Chebyshev polynomials, :func:`rkc_coefficients`);
* **error estimate** ``e = (4/5)(Y_0 - Y_s) + (2/5) dt (F_0 + F(Y_s))`` (third order local
  error of the second order solution), per cell the position error ``e_i = |e_r| + (l/2 +
  r0)|e_θ|`` (µm; centre plus cap tip by rotation), and the step is accepted when the RMS of
  ``e_i`` over the moving cells is at most ``tolerance d0`` (the weighted RMS norm of rkc.f and
  SUNDIALS). ``F(Y_s)`` is the next step's ``F_0`` (first same as last), so an accepted step
  costs s evaluations;
* **step control** ``dt_new = dt min(10, max(0.1, 0.8 err^{-1/3}))`` (no growth after a
  rejection), capped so that no centre and no uncapped cap tip moves more than ``max_move d0``
  at the rate ``F_0`` in a step, and by ``S_MAX`` stages.

Why the RMS and not the largest ``e_i``: the contact forces are discontinuous where the closest
points of two nearly parallel rods jump from one end of their overlap to the other, and in a
dense colony some cell crosses such a switch in almost every step, with an error of first order
in dt. With the largest ``e_i`` those crossings set every step: on a 4795-cell agents-paper
colony a coupling step took about 40 times the force evaluations of the RMS at the same
tolerance; with the RMS the colony after the step is within 0.02 d0 of a tight reference
everywhere (README, Performance). With the default ``tolerance`` the relative error of a
relaxing Hertz pair stays within 2% (tested); the global error falls like ``tolerance^{2/3}``.

What was measured in choosing the scheme (README, Performance): in grown colonies the steps of
this integrator are set by the error control, not by the stiffness (a few stages per step), so
the stabilised step removes the stiffness bound that set 98% of the explicit Euler sub-steps;
but the force switches of the closest-point contact law, not the stiffness, then set the work
per coupling step, which stays close to Euler's at equal accuracy.

Torque and force chatter
------------------------
For two nearly parallel rods the torque (and, less, the force) of their contact is
discontinuous where the closest points switch: a short daughter pressed between two neighbours
chatters across the switching orientation. Each cell brackets its switching points: when its ω
at a stage or at the end of a step has the opposite sign of its ω at the start (for the force:
a negative dot product of the velocities), a switching point lies within the orientations
(positions) its stages visited. The error of such a cell in that step is at most that bracket
(its estimate is replaced by the bracket when that is smaller), and from the next step on its
rotation (displacement) per step is capped at half the bracket, halved again at every further
reversal; without one the cap grows by ``CAP_GROWTH`` = 1.2 per step and is dropped once it
allows ``max_move d0``. The cap holds at every stage, a capped cell's motion does not enter the
error estimate or the ``max_move`` bound, and a cap never falls below ``CAP_FLOOR`` × the
tolerance. The cell thus converges onto the switching orientation (the Filippov sliding
solution of the discontinuous dynamics) instead of oscillating around it. The caps outlive a
call when the caller passes them back (``chatter``): in a grown colony most cells sit on a
switch, and a call that starts with none capped finds them again only through rejected steps
of ~1e-6 h at the start of every call. Carrying them saves about a third of the force
evaluations of a grown colony, but a carried cap limits a cell's motion without entering the
error estimate, so the error no longer falls with ``tolerance`` in a transient (measured on an
inoculum: README, Performance); the agent model therefore starts every call uncapped.

Line contact (``CellParams.line_contact``)
-----------------------------------------
The caps make the switches tractable but do not remove them: in a grown colony the median cell
sits on one (its instantaneous tip speed by rotation is ~150 µm/h while it does not turn), and
a step without caps has a first-order rotation error on every such cell. With a line-contact
width ``W > 0`` the contacts of nearly parallel rods act at the load centroid of their line
contact instead of the closest points (:mod:`particles.geometry`): the torque is continuous
through the parallel orientation, the median cell's error per step falls by orders of
magnitude, and the steps are set by the few short daughters wedged between neighbours at large
angles. It changes the model (the lever arm of a side-by-side contact is no longer the closest
point's, README, Performance, says what it changes in a colony), so it is off by default. The
stiffness bound ``Λ`` includes the torque stiffness of the moving lever arm
(:mod:`particles.forces`).

Neighbour list
--------------
Inside :func:`relax` a Verlet list of pairs whose axis distance is below ``d0 + skin`` is built
from a periodic cell list (cutoff ``max(l) + d0 + skin``). Any point of an axis moves by at most
``|Δr| + (l/2)|Δθ|`` since the last build, so an axis distance changes by at most the sum of two
such bounds. Every stage checks that the two largest bounds add up to at most ``skin``; a step
with a stage that does not is abandoned, the list rebuilt at the start of the step and the step
retried (with half the step if it fails straight after a rebuild). After an accepted step the
list is rebuilt when the bounds reach ``skin/2``. Lengths do not change inside :func:`relax`. At
every rebuild the working copies of the cells are counting-sorted by bin, so that neighbours are
close in memory whatever the storage order of the state; the result is written back in the
caller's order. The whole step loop runs inside one numba function and allocates nothing per
step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .forces import (
    _pair_forces,
    contact_forces_reference,
    contact_stiffness_reference,
)
from .geometry import min_image_wrapped
from .neighbours import _bin_sort, _sorted_pairs, brute_force_pairs
from .params import CellParams
from .state import Box, CellState

__all__ = [
    "RelaxInfo",
    "chatter_after_division",
    "no_chatter",
    "relax",
    "relax_reference",
    "rkc_coefficients",
    "rkc_error_estimate",
    "rkc_stages",
    "velocities",
]

#: growth factor per step of the rotation bound of a cell in chatter (halved at each flip)
CAP_GROWTH = 1.2

#: smallest cap of a cell in chatter, as a fraction of the tolerance of its cap tip
CAP_FLOOR = 1e-3

#: damping of the RKC2 stability polynomial (Sommeijer, Shampine & Verwer 1998)
RKC_DAMPING = 2.0 / 13.0

#: the stage count is chosen for ``RHO_MARGIN`` × the bound ρ at the start of the step: the
#: Hertz stiffness ``k ∝ h^{1/2}`` grows within the step, and ρ leaves out the (smaller by
#: ~h/d0) geometric stiffness of the rotating contact normal
RHO_MARGIN = 1.25

#: largest number of stages of one step (round-off in the Chebyshev recurrence stays small)
S_MAX = 200


#: colonies from this many cells on use numba's threads by default (two threads against one:
#: 1.09x the cell-evaluations per second at 1000 cells, 0.61x at 300; README, Performance)
PARALLEL_MIN_CELLS = 1000

#: bounds of the step-size factor of the controller
FAC_MIN, FAC_MAX, FAC_SAFE = 0.1, 10.0, 0.8


@dataclass(frozen=True)
class RelaxInfo:
    """Diagnostics of a :func:`relax` call.

    Attributes
    ----------
    t : float
        Time integrated (h); equals ``t_span`` unless ``max_steps`` stopped the run.
    n_steps : int
        Steps attempted (accepted and rejected).
    n_evals : int
        Force evaluations (all stages of all steps, the work measure).
    n_rejected : int
        Steps rejected by the error control.
    n_rebuilds : int
        Neighbour-list builds (including the first).
    max_overlap : float
        Largest overlap h (µm) at any accepted step end.
    final_overlap : float
        Largest overlap h (µm) at the end.
    dt_min, dt_max : float
        Smallest and largest accepted step (h).
    max_stages : int
        Most stages in one step.
    limits : tuple of int
        What set each accepted step: (end of the span, ``max_move``, error control, ``S_MAX``).
    dt_next : float
        The step the controller proposes after the last one (h): pass it as ``dt0`` to the next
        call.
    """

    t: float
    n_steps: int
    n_evals: int
    n_rejected: int
    n_rebuilds: int
    max_overlap: float
    final_overlap: float
    dt_min: float
    dt_max: float
    max_stages: int = 0
    limits: tuple[int, int, int, int] = (0, 0, 0, 0)
    dt_next: float = 0.0


def velocities(
    fx, fy, tau, length, params: CellParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Overdamped velocities ``v = F/(ζ l_eff)``, ``ω = 12 τ/(ζ l_eff³)``, ``l_eff = max(l, d0)``.

    Returns ``(vx, vy, omega)`` in µm/h and rad/h.
    """
    le = np.maximum(np.asarray(length, np.float64), params.d0)
    zl = params.zeta * le
    return np.asarray(fx) / zl, np.asarray(fy) / zl, 12.0 * np.asarray(tau) / (zl * le * le)


@numba.njit(cache=True)
def _stages(dt, rho):
    """Stages of an RKC2 step of length ``dt`` for the spectral bound ``rho`` (before S_MAX)."""
    z = dt * RHO_MARGIN * rho
    return max(2, 1 + int(np.sqrt(1.0 + 1.54 * z)))


def rkc_stages(dt: float, rho: float) -> int:
    """Stages ``s = max(2, 1 + ⌊(1 + 1.54 dt RHO_MARGIN ρ)^{1/2}⌋)`` of a step (before S_MAX)."""
    return int(_stages(float(dt), float(rho)))


@numba.njit(cache=True)
def _coefficients(s, coef):
    """RKC2 coefficients into ``coef`` (shape (4, >= s+1)): rows μ, ν, μ̃, a_{j-1} for j = 2..s;
    ``coef[2, 1] = μ̃_1``. Chebyshev recurrences of rkc.f (Sommeijer et al. 1998)."""
    w0 = 1.0 + RKC_DAMPING / (s * s)
    temp1 = w0 * w0 - 1.0
    temp2 = np.sqrt(temp1)
    arg = s * np.log(w0 + temp2)
    w1 = np.sinh(arg) * temp1 / (np.cosh(arg) * s * temp2 - w0 * np.sinh(arg))
    bjm1 = 1.0 / (2.0 * w0) ** 2
    bjm2 = bjm1
    coef[2, 1] = w1 * bjm1
    zjm1 = w0
    zjm2 = 1.0
    dzjm1 = 1.0
    dzjm2 = 0.0
    d2zjm1 = 0.0
    d2zjm2 = 0.0
    for j in range(2, s + 1):
        zj = 2.0 * w0 * zjm1 - zjm2
        dzj = 2.0 * w0 * dzjm1 - dzjm2 + 2.0 * zjm1
        d2zj = 2.0 * w0 * d2zjm1 - d2zjm2 + 4.0 * dzjm1
        bj = d2zj / (dzj * dzj)
        ajm1 = 1.0 - zjm1 * bjm1
        mu = 2.0 * w0 * bj / bjm1
        coef[0, j] = mu
        coef[1, j] = -bj / bjm2
        coef[2, j] = mu * w1 / w0
        coef[3, j] = ajm1
        bjm2 = bjm1
        bjm1 = bj
        zjm2 = zjm1
        zjm1 = zj
        dzjm2 = dzjm1
        dzjm1 = dzj
        d2zjm2 = d2zjm1
        d2zjm1 = d2zj


def rkc_coefficients(s: int) -> np.ndarray:
    """RKC2 coefficients of an s-stage step, shape (4, s+1): rows ``μ_j, ν_j, μ̃_j, a_{j-1}``
    (columns j = 2..s; ``[2, 1]`` is ``μ̃_1``), see the module docstring."""
    if s < 2:
        raise ValueError(f"RKC2 needs s >= 2 stages, got {s}")
    coef = np.zeros((4, s + 1))
    _coefficients(int(s), coef)
    return coef


@numba.njit(cache=True, inline="always")
def _wrap(v, L):
    """Map a coordinate into [0, L) (a value that rounds to L maps to 0)."""
    if v < 0.0 or v >= L:
        v -= L * np.floor(v / L)
        if v >= L:
            v = 0.0
    return v


# rows of the per-cell work array of the kernel (sorted along with the cells at every rebuild)
(
    _WX, _WY, _WTH, _UX, _UY, _HALF, _ILEFF, _HELD, _X0, _Y0, _TH0, _F0X, _F0Y, _F0W,
    _D1X, _D1Y, _D1W, _D2X, _D2Y, _D2W, _FX, _FY, _TAU, _LAM, _AX, _AY, _ATH, _CAP, _FLIP, _EXC,
    _CAPV, _FLIPV, _EXCV, _UX0, _UY0,
) = range(35)  # fmt: skip
_NROW = 35


#: rotations below this (rad) turn the step-start axis by Taylor polynomials of cos and sin
#: (the first omitted terms, x⁸/8! and x⁹/9!, are below 1e-18), saving the library calls
ROT_SERIES = 0.02


@numba.njit(cache=True, inline="always")
def _cos_sin(a):
    """``(cos a, sin a)``; by their Taylor polynomials for ``|a| < ROT_SERIES``."""
    if abs(a) < ROT_SERIES:
        a2 = a * a
        c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0)))
        s = a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0))))
        return c, s
    return np.cos(a), np.sin(a)


@numba.njit(cache=True)
def _rebuild(S, perm, tmp, itmp, Lx, Ly, cutoff, d0, skin, pi, pj):
    """Sort the rows of the work array by bin (memory locality) and build the Verlet list on
    them (at the step-start positions). Pairs of two held cells, which cannot move each other,
    are dropped."""
    n = S.shape[1]
    nbx = max(1, int(np.floor(Lx / cutoff)))
    nby = max(1, int(np.floor(Ly / cutoff)))
    start, order = _bin_sort(S[_WX], S[_WY], n, Lx, Ly, nbx, nby)
    for k in range(S.shape[0]):
        col = S[k]
        for a in range(n):
            tmp[a] = col[order[a]]
        col[:] = tmp
    for a in range(n):
        itmp[a] = perm[order[a]]
    perm[:] = itmp
    pi, pj, npairs = _sorted_pairs(
        S[_WX], S[_WY], S[_UX], S[_UY], S[_HALF], Lx, Ly, nbx, nby, start, cutoff, d0, skin,
        True, pi, pj,
    )  # fmt: skip
    held = S[_HELD]
    kept = 0
    for k in range(npairs):
        if held[pi[k]] == 0.0 or held[pj[k]] == 0.0:
            pi[kept] = pi[k]
            pj[kept] = pj[k]
            kept += 1
    for a in range(n):
        S[_AX, a] = 0.0
        S[_AY, a] = 0.0
        S[_ATH, a] = 0.0
    return pi, pj, kept


@numba.njit(cache=True, parallel=True)
def _pair_forces_chunked(
    x, y, ux, uy, half, ileff, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, fx, fy, tau, lam,
    want_lam, buf,
):  # fmt: skip
    """:func:`particles.forces._pair_forces` with the pairs cut into ``buf.shape[0]`` contiguous
    chunks, each accumulated into its own buffer by one thread (``prange``), then summed per cell
    in chunk order: the result depends on the number of chunks, never on the scheduling."""
    nchunk = buf.shape[0]
    n = fx.size
    hm = np.zeros(nchunk)
    ncs = np.zeros(nchunk, dtype=np.int64)
    for c in numba.prange(nchunk):
        a = c * npairs // nchunk
        b = (c + 1) * npairs // nchunk
        for k in range(4):
            for i in range(n):
                buf[c, k, i] = 0.0
        h, m = _pair_forces(
            x, y, ux, uy, half, ileff, pi[a:b], pj[a:b], b - a, Lx, Ly, d0, E, line, zeta,
            buf[c, 0], buf[c, 1], buf[c, 2], buf[c, 3], want_lam,
        )  # fmt: skip
        hm[c] = h
        ncs[c] = m
    for i in numba.prange(n):
        sx = 0.0
        sy = 0.0
        st = 0.0
        sl = 0.0
        for c in range(nchunk):
            sx += buf[c, 0, i]
            sy += buf[c, 1, i]
            st += buf[c, 2, i]
            sl += buf[c, 3, i]
        fx[i] = sx
        fy[i] = sy
        tau[i] = st
        lam[i] = sl
    return hm.max(), ncs.sum()


@numba.njit(cache=True, parallel=True)
def _evaluate(
    S, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, want_lam, act, n_act, idle, n_idle, buf
):
    """Velocities at the positions in the work array into rows FX, FY, TAU (and the stiffness
    bound into LAM); held cells get zeros. Returns ``(max overlap, contacts, max Λ)``."""
    fx = S[_FX]
    fy = S[_FY]
    tau = S[_TAU]
    lam = S[_LAM]
    n = S.shape[1]
    for i in numba.prange(n):
        fx[i] = 0.0
        fy[i] = 0.0
        tau[i] = 0.0
        lam[i] = 0.0
    if buf.shape[0] > 1:
        hmax, nc = _pair_forces_chunked(
            S[_WX], S[_WY], S[_UX], S[_UY], S[_HALF], S[_ILEFF], pi, pj, npairs, Lx, Ly, d0, E,
            line, zeta, fx, fy, tau, lam, want_lam, buf,
        )  # fmt: skip
    else:
        hmax, nc = _pair_forces(
            S[_WX], S[_WY], S[_UX], S[_UY], S[_HALF], S[_ILEFF], pi, pj, npairs, Lx, Ly, d0, E,
            line, zeta, fx, fy, tau, lam, want_lam,
        )  # fmt: skip
    izeta = 1.0 / zeta
    for q in range(n_idle):
        i = idle[q]
        fx[i] = 0.0
        fy[i] = 0.0
        tau[i] = 0.0
        lam[i] = 0.0
    ileff = S[_ILEFF]
    for q in numba.prange(n_act):
        i = act[q]
        il = ileff[i]
        mob = izeta * il
        fx[i] *= mob
        fy[i] *= mob
        tau[i] *= 12.0 * mob * il * il
    lammax = 0.0
    if want_lam:
        for q in range(n_act):
            v = lam[act[q]]
            if v > lammax:
                lammax = v
    return hmax, nc, lammax


@numba.njit(cache=True)
def _two_largest(v, m):
    """Sum of the two largest of ``v[:m]`` (>= 0), i.e. of the two largest moves."""
    m1 = 0.0
    m2 = 0.0
    for q in range(m):
        d = v[q]
        if d > m1:
            m2 = m1
            m1 = d
        elif d > m2:
            m2 = d
    return m1 + m2


@numba.njit(cache=True)
def _place(S, i, dx, dy, dth, Lx, Ly):
    """Put cell i at its step-start position plus ``(dx, dy, dth)`` (the rotation capped)."""
    cap = S[_CAP, i]
    if cap >= 0.0 and abs(dth) > cap:
        dth = cap if dth > 0.0 else -cap
    capv = S[_CAPV, i]
    if capv >= 0.0:
        dd = np.sqrt(dx * dx + dy * dy)
        if dd > capv:
            dx *= capv / dd
            dy *= capv / dd
    S[_WX, i] = _wrap(S[_X0, i] + dx, Lx)
    S[_WY, i] = _wrap(S[_Y0, i] + dy, Ly)
    if dth != 0.0 or S[_WTH, i] != S[_TH0, i]:
        # the axis turned by dth from the step start's (u0 = (cos θ0, sin θ0))
        S[_WTH, i] = S[_TH0, i] + dth
        c, s = _cos_sin(dth)
        ux0 = S[_UX0, i]
        uy0 = S[_UY0, i]
        S[_UX, i] = ux0 * c - uy0 * s
        S[_UY, i] = uy0 * c + ux0 * s
    return dth, dx, dy


@numba.njit(cache=True)
def _bracket(S, i, etol, r0):
    """Bracket the switch of cell i if its torque (force) reversed within the step: a switching
    point lies within the orientations (positions) its stages visited, so its rotation
    (displacement) per step is capped at half that range, or at half its cap if that is
    smaller; never below ``CAP_FLOOR`` × the tolerance. Only an accepted step brackets: the
    stages of a step that crosses a switch by more than the tolerance carry no sign information
    (the force is discontinuous), and a cell capped on such a range is not brought onto its
    switch (tried: the sandwiched rod of the tests then stays tilted)."""
    if S[_FLIP, i] > 0.0:
        S[_CAP, i] = _halved_cap(S[_CAP, i], S[_EXC, i], CAP_FLOOR * etol / (S[_HALF, i] + r0))
    if S[_FLIPV, i] > 0.0:
        S[_CAPV, i] = _halved_cap(S[_CAPV, i], S[_EXCV, i], CAP_FLOOR * etol)


@numba.njit(cache=True)
def _halved_cap(cap, exc, floor):
    """Half the range ``exc`` a reversing cell visited, or half its cap ``cap`` (negative: none)
    if that is smaller; never below ``floor``."""
    if cap < 0.0 or exc < cap:
        cap = 0.5 * exc
    else:
        cap *= 0.5
    return max(cap, floor)


@numba.njit(cache=True)
def _moving(held, act, idle):
    """Split the cells into those that move (``act``) and held ones (``idle``), each in order."""
    m = 0
    k = 0
    for i in range(held.size):
        if held[i] == 0.0:
            act[m] = i
            m += 1
        else:
            idle[k] = i
            k += 1
    return m, k


@numba.njit(cache=True, parallel=True)
def _relax_kernel(
    x, y, theta, length, held, n, Lx, Ly, d0, E, line, zeta, tol, max_move, skin, t_span, max_steps,
    dt0, nchunk, chat,
):  # fmt: skip
    """Integrate the overdamped mechanics of cells ``0..n-1`` in place (module docstring).

    Cells with ``held > 0`` do not move (they push the others). ``chat`` (shape (2, n)) holds
    each cell's chatter caps (rotation, rad; displacement, µm; negative: none) at the start and
    receives them at the end. Works on bin-sorted copies (re-sorted at every neighbour-list
    rebuild) and writes the result back in the original order. Returns ``(t, n_steps, n_evals,
    n_rejected, n_rebuilds, max_overlap, final_overlap, dt_min, dt_max, max_stages, limits,
    dt_next)``.
    """
    r0 = 0.5 * d0
    step = max_move * d0
    etol = tol * d0
    S = np.zeros((_NROW, n))
    perm = np.empty(n, dtype=np.int64)
    tmp = np.empty(n)
    itmp = np.empty(n, dtype=np.int64)
    coef = np.zeros((4, S_MAX + 1))
    buf = np.zeros((nchunk if nchunk > 1 else 0, 4, n))  # per-thread force buffers
    # per-cell scratch of the parallel loops (moves, errors, rates), reduced serially in cell
    # order afterwards: the result does not depend on the number of threads
    sc = np.zeros(n)
    sc2 = np.zeros(n)
    lmax = 0.0
    for i in range(n):
        S[_HELD, i] = held[i]
        S[_WX, i] = _wrap(x[i], Lx)
        S[_WY, i] = _wrap(y[i], Ly)
        S[_WTH, i] = theta[i]
        S[_UX, i] = np.cos(theta[i])
        S[_UY, i] = np.sin(theta[i])
        S[_UX0, i] = S[_UX, i]
        S[_UY0, i] = S[_UY, i]
        S[_HALF, i] = 0.5 * length[i]
        S[_ILEFF, i] = 1.0 / max(length[i], d0)
        S[_CAP, i] = chat[0, i]
        S[_CAPV, i] = chat[1, i]
        perm[i] = i
        if length[i] > lmax:
            lmax = length[i]
    cutoff = lmax + d0 + skin
    pi = np.empty(max(16, 4 * n), dtype=np.int64)
    pj = np.empty(max(16, 4 * n), dtype=np.int64)
    pi, pj, npairs = _rebuild(S, perm, tmp, itmp, Lx, Ly, cutoff, d0, skin, pi, pj)
    n_rebuilds = 1
    act = np.empty(n, dtype=np.int64)
    idle = np.empty(n, dtype=np.int64)
    n_act, n_idle = _moving(S[_HELD], act, idle)
    hmax, nc, rho = _evaluate(S, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, True, act, n_act, idle,
                              n_idle, buf)  # fmt: skip
    n_evals = 1
    for i in range(n):
        S[_X0, i] = S[_WX, i]
        S[_Y0, i] = S[_WY, i]
        S[_TH0, i] = S[_WTH, i]
        S[_F0X, i] = S[_FX, i]
        S[_F0Y, i] = S[_FY, i]
        S[_F0W, i] = S[_TAU, i]
    hmax_all = hmax
    t = 0.0
    n_steps = 0
    n_rejected = 0
    dt_min = np.inf
    dt_max = 0.0
    s_most = 0
    limits = np.zeros(4, dtype=np.int64)
    h = dt0
    fresh = True  # a new step-start state: update the chatter caps
    rejected = False  # the last attempt was rejected (no growth of the step)
    just_rebuilt = True
    vmax = 0.0
    wmax = 0.0
    while t < t_span and n_steps < max_steps:
        remaining = t_span - t
        if nc == 0:
            # nothing touches: nothing moves for the rest of the span
            limits[0] += 1
            dt_min = min(dt_min, remaining)
            dt_max = max(dt_max, remaining)
            n_steps += 1
            t = t_span
            break
        if fresh:
            for q in numba.prange(n_act):
                i = act[q]
                vx = S[_F0X, i]
                vy = S[_F0Y, i]
                w = S[_F0W, i]
                tip = S[_HALF, i] + r0
                cap = S[_CAP, i]
                if cap >= 0.0:
                    cap *= CAP_GROWTH
                    if cap * tip >= step:
                        cap = -1.0  # out of chatter
                    S[_CAP, i] = cap
                capv = S[_CAPV, i]
                if capv >= 0.0:
                    capv *= CAP_GROWTH
                    if capv >= step:
                        capv = -1.0
                    S[_CAPV, i] = capv
                # a capped cell does not set the step
                sc[q] = vx * vx + vy * vy if capv < 0.0 else 0.0
                sc2[q] = abs(w) * tip if cap < 0.0 else 0.0
            vmax2 = 0.0
            wmax = 0.0
            for q in range(n_act):
                vmax2 = max(vmax2, sc[q])
                wmax = max(wmax, sc2[q])
            vmax = np.sqrt(vmax2)
            if h <= 0.0:  # first step without a hint: move no cell more than tol d0
                h = remaining
                if rho > 0.0:
                    h = min(h, 1.0 / rho)
                if vmax > 0.0:
                    h = min(h, etol / vmax)
                if wmax > 0.0:
                    h = min(h, etol / wmax)
            fresh = False
        dt = h
        which = 2
        if remaining <= dt:
            dt = remaining
            which = 0
        if vmax > 0.0 and step / vmax < dt:
            dt = step / vmax
            which = 1
        if wmax > 0.0 and step / wmax < dt:
            dt = step / wmax
            which = 1
        s = _stages(dt, rho)
        if s > S_MAX:
            s = S_MAX
            dt = ((S_MAX - 1.0) ** 2 - 1.0) / (1.54 * RHO_MARGIN * rho)
            which = 3
        _coefficients(s, coef)
        # ---- stages: D_1, then D_j from D_{j-1} (rows D1), D_{j-2} (rows D2)
        ok = True
        mus1 = coef[2, 1] * dt
        for q in numba.prange(n_act):
            i = act[q]
            dx = mus1 * S[_F0X, i]
            dy = mus1 * S[_F0Y, i]
            dw = mus1 * S[_F0W, i]
            S[_D2X, i] = 0.0
            S[_D2Y, i] = 0.0
            S[_D2W, i] = 0.0
            S[_D1X, i] = dx
            S[_D1Y, i] = dy
            S[_D1W, i] = dw
            dc, cx, cy = _place(S, i, dx, dy, dw, Lx, Ly)
            S[_FLIP, i] = 0.0
            S[_EXC, i] = abs(dc)
            S[_FLIPV, i] = 0.0
            S[_EXCV, i] = np.sqrt(cx * cx + cy * cy)
            ax = S[_AX, i] + cx
            ay = S[_AY, i] + cy
            sc[q] = np.sqrt(ax * ax + ay * ay) + S[_HALF, i] * abs(S[_ATH, i] + dc)
        if _two_largest(sc, n_act) > skin:
            ok = False
        j = 2
        while ok and j <= s:
            _evaluate(S, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, False, act, n_act, idle, n_idle,
                      buf)  # fmt: skip
            n_evals += 1
            mu = coef[0, j]
            nu = coef[1, j]
            mus = coef[2, j] * dt
            ajm1 = coef[3, j]
            for q in numba.prange(n_act):
                i = act[q]
                dx = mu * S[_D1X, i] + nu * S[_D2X, i] + mus * (S[_FX, i] - ajm1 * S[_F0X, i])
                dy = mu * S[_D1Y, i] + nu * S[_D2Y, i] + mus * (S[_FY, i] - ajm1 * S[_F0Y, i])
                dw = mu * S[_D1W, i] + nu * S[_D2W, i] + mus * (S[_TAU, i] - ajm1 * S[_F0W, i])
                if S[_TAU, i] * S[_F0W, i] < 0.0:
                    S[_FLIP, i] = 1.0  # the torque reversed within the step
                if S[_FX, i] * S[_F0X, i] + S[_FY, i] * S[_F0Y, i] < 0.0:
                    S[_FLIPV, i] = 1.0  # and the force
                S[_D2X, i] = S[_D1X, i]
                S[_D2Y, i] = S[_D1Y, i]
                S[_D2W, i] = S[_D1W, i]
                S[_D1X, i] = dx
                S[_D1Y, i] = dy
                S[_D1W, i] = dw
                dc, cx, cy = _place(S, i, dx, dy, dw, Lx, Ly)
                if abs(dc) > S[_EXC, i]:
                    S[_EXC, i] = abs(dc)
                dd = np.sqrt(cx * cx + cy * cy)
                if dd > S[_EXCV, i]:
                    S[_EXCV, i] = dd
                ax = S[_AX, i] + cx
                ay = S[_AY, i] + cy
                sc[q] = np.sqrt(ax * ax + ay * ay) + S[_HALF, i] * abs(S[_ATH, i] + dc)
            if _two_largest(sc, n_act) > skin:
                ok = False
            j += 1
        if not ok:
            # a stage left the Verlet list's skin: back to the step start, rebuild, retry
            for q in numba.prange(n_act):
                _place(S, act[q], 0.0, 0.0, 0.0, Lx, Ly)
            if just_rebuilt:
                h = 0.5 * dt
            else:
                pi, pj, npairs = _rebuild(S, perm, tmp, itmp, Lx, Ly, cutoff, d0, skin, pi, pj)
                n_rebuilds += 1
                n_act, n_idle = _moving(S[_HELD], act, idle)
                just_rebuilt = True
                h = dt
            continue
        # ---- F(Y_s) (with the stiffness bound) and the error estimate
        hs, ncs, rhos = _evaluate(S, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, True, act, n_act,
                                  idle, n_idle, buf)  # fmt: skip
        n_evals += 1
        n_steps += 1
        if s > s_most:
            s_most = s
        for q in numba.prange(n_act):
            i = act[q]
            if S[_TAU, i] * S[_F0W, i] < 0.0:
                S[_FLIP, i] = 1.0
            if S[_FX, i] * S[_F0X, i] + S[_FY, i] * S[_F0Y, i] < 0.0:
                S[_FLIPV, i] = 1.0
            # a cell whose force (torque) reversed within the step lies within the bracket of
            # the positions (orientations) its stages visited: that bounds its error
            tip = S[_HALF, i] + r0
            e = 0.0
            if S[_CAPV, i] < 0.0:
                ex = 0.4 * dt * (S[_F0X, i] + S[_FX, i]) - 0.8 * S[_D1X, i]
                ey = 0.4 * dt * (S[_F0Y, i] + S[_FY, i]) - 0.8 * S[_D1Y, i]
                e = np.sqrt(ex * ex + ey * ey)
                if S[_FLIPV, i] > 0.0 and S[_EXCV, i] < e:
                    e = S[_EXCV, i]
            if S[_CAP, i] < 0.0:
                ew = tip * abs(0.4 * dt * (S[_F0W, i] + S[_TAU, i]) - 0.8 * S[_D1W, i])
                if S[_FLIP, i] > 0.0 and tip * S[_EXC, i] < ew:
                    ew = tip * S[_EXC, i]
                e += ew
            sc[q] = e * e
        err = 0.0
        for q in range(n_act):
            err += sc[q]
        if n_act > 0:
            err = np.sqrt(err / n_act)
        err /= etol
        if err <= 1.0:
            fac = FAC_MAX
            if err > 0.0:
                fac = min(FAC_MAX, max(FAC_MIN, FAC_SAFE * err ** (-1.0 / 3.0)))
            if rejected:
                fac = min(fac, 1.0)
            hn = dt * fac
            if which == 0 or which == 1:
                hn = max(hn, h)  # a step cut short by the span or max_move does not shrink h
            h = hn
            rejected = False
            t = t_span if which == 0 else t + dt
            limits[which] += 1
            dt_min = min(dt_min, dt)
            dt_max = max(dt_max, dt)
            for q in numba.prange(n_act):
                i = act[q]
                cx = min_image_wrapped(S[_WX, i] - S[_X0, i], Lx, 0.5 * Lx)
                cy = min_image_wrapped(S[_WY, i] - S[_Y0, i], Ly, 0.5 * Ly)
                S[_X0, i] = S[_WX, i]
                S[_Y0, i] = S[_WY, i]
                dc = S[_WTH, i] - S[_TH0, i]
                S[_TH0, i] = S[_WTH, i]
                S[_UX0, i] = S[_UX, i]
                S[_UY0, i] = S[_UY, i]
                _bracket(S, i, etol, r0)
                ax = S[_AX, i] + cx
                ay = S[_AY, i] + cy
                ath = S[_ATH, i] + dc
                S[_AX, i] = ax
                S[_AY, i] = ay
                S[_ATH, i] = ath
                S[_F0X, i] = S[_FX, i]
                S[_F0Y, i] = S[_FY, i]
                S[_F0W, i] = S[_TAU, i]
                sc[q] = np.sqrt(ax * ax + ay * ay) + S[_HALF, i] * abs(ath)
            moved = _two_largest(sc, n_act)
            hmax = hs
            nc = ncs
            rho = rhos
            if hmax > hmax_all:
                hmax_all = hmax
            fresh = True
            just_rebuilt = False
            if moved > 0.5 * skin and t < t_span and n_steps < max_steps:
                pi, pj, npairs = _rebuild(S, perm, tmp, itmp, Lx, Ly, cutoff, d0, skin, pi, pj)
                n_rebuilds += 1
                n_act, n_idle = _moving(S[_HELD], act, idle)
                just_rebuilt = True
        else:
            n_rejected += 1
            rejected = True
            h = dt * max(FAC_MIN, min(FAC_SAFE, FAC_SAFE * err ** (-1.0 / 3.0)))
            for q in numba.prange(n_act):
                _place(S, act[q], 0.0, 0.0, 0.0, Lx, Ly)
    for a in range(n):
        i = perm[a]
        x[i] = S[_X0, a]
        y[i] = S[_Y0, a]
        theta[i] = S[_TH0, a]
        chat[0, i] = S[_CAP, a]
        chat[1, i] = S[_CAPV, a]
    if dt_min == np.inf:
        dt_min = 0.0
    return (t, n_steps, n_evals, n_rejected, n_rebuilds, hmax_all, hmax, dt_min, dt_max, s_most,
            limits, h)  # fmt: skip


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


def _check_held(held, n: int) -> np.ndarray:
    """``held`` as a float64 array of 0/1 (zeros when None)."""
    if held is None:
        return np.zeros(n)
    h = np.asarray(held)
    if h.shape != (n,) or h.dtype != bool:
        raise ValueError(f"held must be a boolean array of shape ({n},), got {h.dtype} {h.shape}")
    return h.astype(np.float64)


def _info(out) -> RelaxInfo:
    t, ns, ne, nr, nb, hall, hfin, dmin, dmax, smax, limits, hnext = out
    return RelaxInfo(
        float(t), int(ns), int(ne), int(nr), int(nb), float(hall), float(hfin), float(dmin),
        float(dmax), int(smax), tuple(int(v) for v in limits), float(hnext),
    )  # fmt: skip


def relax(
    state: CellState,
    params: CellParams,
    box: Box,
    t_span: float,
    *,
    max_steps: int | None = None,
    held: np.ndarray | None = None,
    dt0: float | None = None,
    threads: int | None = None,
    chatter: np.ndarray | None = None,
) -> tuple[CellState, RelaxInfo]:
    """Integrate the overdamped mechanics over ``t_span`` hours by error-controlled RKC2 steps.

    Parameters
    ----------
    state : CellState
        Cells; donated (updated in place and returned).
    params : CellParams
        Uses ``d0, E, line_contact, zeta, tolerance, max_move, skin``.
    box : Box
        Periodic box; needs ``min(Lx, Y) >= 2 (max l + d0)`` so that the minimum image is the
        only image in contact.
    t_span : float
        Time to integrate (h), >= 0.
    max_steps : int, optional
        Stop after this many steps (accepted or rejected) even if ``t_span`` is not reached
        (``info.t`` tells).
    held : ndarray of bool, optional
        Cells held in place (walls, obstacles, fixtures in tests): they push the others but do not
        move; pairs of two held cells are not evaluated. Default: none.
    dt0 : float, optional
        First step to try (h), e.g. ``info.dt_next`` of the previous call. Default: one that
        moves no cell more than ``tolerance d0``.
    threads : int, optional
        Chunks of the contact loop, run in parallel on up to ``numba.get_num_threads()``
        threads with one force buffer each and summed in chunk order; the per-cell loops of the
        step run on the same threads, each cell on its own, their sums (the error norm) taken
        serially in cell order. The same input and chunk count therefore give the same result
        bit for bit, whatever the number of threads that ran it. Default: as many chunks as
        numba has threads (``NUMBA_NUM_THREADS``, or ``numba.set_num_threads``) for colonies
        of at least ``PARALLEL_MIN_CELLS`` cells, one (serial) below, where the threads'
        barriers cost more than they share (README, Performance).
    chatter : ndarray, shape (2, n), optional
        The cells' chatter caps (module docstring; row 0 the rotation cap in rad, row 1 the
        displacement cap in µm, negative for none), read at the start and overwritten with
        their values at the end, in the caller's order. Pass the array of the previous call
        (with new cells set to -1) so that a cell held on its closest-point switch stays
        bracketed from one call to the next instead of being found again by a rejected step.
        Default: no cell capped, nothing returned.

    Returns
    -------
    state : CellState
        The same object, positions (wrapped into the box) and orientations updated.
    info : RelaxInfo
        Steps, force evaluations, rejections, rebuilds, overlaps, step sizes.
    """
    if not t_span >= 0:
        raise ValueError(f"t_span must be >= 0, got {t_span}")
    ms = np.iinfo(np.int64).max if max_steps is None else int(max_steps)
    n = state.n
    hold = _check_held(held, n)
    if n == 0 or t_span == 0 or ms <= 0:
        return state, RelaxInfo(0.0, 0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0)
    skin = _check_box(state, params, box)
    chat = _check_chatter(chatter, n)
    nchunk = _chunks(threads, n)
    before = numba.get_num_threads()
    numba.set_num_threads(min(nchunk, before))
    try:
        out = _relax_kernel(
            state._x, state._y, state._theta, state._length, hold, n, box.Lx, box.Ly,
            params.d0, params.E, params.line_contact, params.zeta, params.tolerance,
            params.max_move, skin,
            float(t_span), ms, _check_dt0(dt0), nchunk, chat,
        )  # fmt: skip
    finally:
        numba.set_num_threads(before)
    return state, _info(out)


def _chunks(threads, n: int) -> int:
    """Chunks of the pair loop: ``threads``, by default numba's thread count from
    ``PARALLEL_MIN_CELLS`` cells on and 1 below."""
    if threads is None:
        return numba.get_num_threads() if n >= PARALLEL_MIN_CELLS else 1
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    return threads


def no_chatter(n: int) -> np.ndarray:
    """Chatter caps of ``n`` cells none of which is capped (the ``chatter`` argument of
    :func:`relax`)."""
    return np.full((2, int(n)), -1.0)


def chatter_after_division(
    chatter: np.ndarray, ids_before: np.ndarray, state: CellState
) -> np.ndarray:
    """The chatter caps of ``state`` after :func:`particles.divide` (or any step that keeps the
    slots of surviving cells and appends new ones).

    A slot that still holds the cell it held before (same id) keeps its caps; a daughter, in
    its mother's slot or appended, starts uncapped: its contacts are new.

    Parameters
    ----------
    chatter : ndarray, shape (2, m)
        The caps of the ``m`` cells before the division.
    ids_before : ndarray of int, shape (m,)
        Their ids before the division.
    state : CellState
        The cells after it (``state.n >= m``).
    """
    m = ids_before.size
    if chatter.shape != (2, m) or state.n < m:
        raise ValueError(f"chatter of shape {chatter.shape} for {m} cells before, {state.n} after")
    out = no_chatter(state.n)
    keep = np.flatnonzero(state.id[:m] == ids_before)
    out[:, keep] = chatter[:, keep]
    return out


def _check_chatter(chatter, n: int) -> np.ndarray:
    """The chatter caps as the kernel's (2, n) float64 array (a fresh one of -1 when None)."""
    if chatter is None:
        return no_chatter(n)
    if not (
        isinstance(chatter, np.ndarray)
        and chatter.shape == (2, n)
        and chatter.dtype == np.float64
        and chatter.flags.c_contiguous
        and chatter.flags.writeable
    ):
        raise ValueError(
            f"chatter must be a writeable C-contiguous float64 array of shape (2, {n})"
        )
    return chatter


def _check_dt0(dt0) -> float:
    if dt0 is None:
        return 0.0
    if not (np.isfinite(dt0) and dt0 >= 0):
        raise ValueError(f"dt0 must be a finite step >= 0 (h), got {dt0}")
    return float(dt0)


# ---------------------------------------------------------------------------- numpy reference


def rkc_error_estimate(dt: float, f0: np.ndarray, fs: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """Embedded error estimate of an RKC2 step (module docstring), numpy:
    ``e = (2/5) dt (F_0 + F(Y_s)) - (4/5) D_s`` with ``D_s = Y_s - Y_0`` the step's displacement
    and ``F`` the velocities at its start and end (the kernel computes the same per cell)."""
    return 0.4 * dt * (f0 + fs) - 0.8 * ds


def _velocities_ref(st, params, box, held):
    """Velocities (held cells: 0), max overlap, contacts and max Λ of the moving cells."""
    x, y, th, ln = st.x, st.y, st.theta, st.length
    d0, E = params.d0, params.E
    i, j = brute_force_pairs(x, y, box, float(ln.max()) + d0)
    keep = ~(held[i] & held[j])
    i, j = i[keep], j[keep]
    lc = params.line_contact
    fx, fy, tau = contact_forces_reference(x, y, th, ln, i, j, box, d0, E, lc)
    lam = contact_stiffness_reference(x, y, th, ln, i, j, box, d0, E, params.zeta, lc)
    from .geometry import segment_closest_reference

    r = segment_closest_reference(
        x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], box.Lx, box.Ly
    )[4]
    h = d0 - r
    on = h > 0
    vx, vy, w = velocities(fx, fy, tau, ln, params)
    v = np.stack([vx, vy, w])
    v[:, held] = 0.0
    lam = np.where(held, 0.0, lam)
    return v, (float(h.max()) if on.any() else 0.0), int(on.sum()), float(lam.max())


def relax_reference(
    state: CellState,
    params: CellParams,
    box: Box,
    t_span: float,
    *,
    max_steps: int | None = None,
    held: np.ndarray | None = None,
    dt0: float | None = None,
    chatter: np.ndarray | None = None,
) -> tuple[CellState, RelaxInfo]:
    """Plain numpy reference of :func:`relax` (brute-force pairs at every evaluation, no Verlet
    list): the same RKC2 stages, error estimate, step control and chatter brackets (``chatter``
    read and written as by :func:`relax`). For testing on small colonies. Donates ``state`` like
    :func:`relax`.
    """
    ms = np.iinfo(np.int64).max if max_steps is None else int(max_steps)
    n = state.n
    held = _check_held(held, n) > 0
    if n == 0 or t_span == 0 or ms <= 0:
        return state, RelaxInfo(0.0, 0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0)
    _check_box(state, params, box)
    d0 = params.d0
    step, etol = params.max_move * d0, params.tolerance * d0
    state.x[:], state.y[:] = box.wrap(state.x, state.y)
    tip = 0.5 * state.length + params.r0
    q0 = np.stack([state.x.copy(), state.y.copy(), state.theta.copy()])
    chat = _check_chatter(chatter, n)
    cap, capv = chat[0].copy(), chat[1].copy()
    moving = ~held
    n_act = int(moving.sum())

    def place(d):
        """Stage position q0 + d, rotation capped by cap and displacement by capv."""
        dth = np.where((cap >= 0) & (np.abs(d[2]) > cap), np.copysign(cap, d[2]), d[2])
        dd = np.hypot(d[0], d[1])
        scale = np.where((capv >= 0) & (dd > capv), capv / np.where(dd > 0, dd, 1.0), 1.0)
        cx = np.where(moving, d[0] * scale, 0.0)
        cy = np.where(moving, d[1] * scale, 0.0)
        dth = np.where(moving, dth, 0.0)
        state.x[:], state.y[:] = box.wrap(q0[0] + cx, q0[1] + cy)
        state.x[held], state.y[held] = q0[0][held], q0[1][held]
        state.theta[:] = q0[2] + dth
        return np.abs(dth), np.hypot(cx, cy)

    f0, hmax, nc, rho = _velocities_ref(state, params, box, held)
    n_evals, hmax_all = 1, hmax
    t, n_steps, n_rej, s_most = 0.0, 0, 0, 0
    limits = [0, 0, 0, 0]
    dts = []
    h = _check_dt0(dt0)
    fresh, rejected = True, False
    vmax = wmax = 0.0

    def bracket(cap, capv, flip, flipv, exc, excv):
        """Caps after the brackets of the cells whose torque (force) reversed in a step."""
        nc_ = np.where((cap < 0) | (exc < cap), 0.5 * exc, 0.5 * cap)
        nv = np.where((capv < 0) | (excv < capv), 0.5 * excv, 0.5 * capv)
        cap = np.where(flip, np.maximum(nc_, CAP_FLOOR * etol / tip), cap)
        capv = np.where(flipv, np.maximum(nv, CAP_FLOOR * etol), capv)
        return cap, capv

    while t < t_span and n_steps < ms:
        remaining = t_span - t
        if nc == 0:
            limits[0] += 1
            dts.append(remaining)
            n_steps += 1
            t = t_span
            break
        if fresh:
            grown = cap * CAP_GROWTH
            cap = np.where(moving & (cap >= 0), np.where(grown * tip >= step, -1.0, grown), cap)
            grown = capv * CAP_GROWTH
            capv = np.where(moving & (capv >= 0), np.where(grown >= step, -1.0, grown), capv)
            vmax = float(np.where(capv < 0, np.hypot(f0[0], f0[1]), 0.0).max())
            wmax = float(np.where(cap < 0, np.abs(f0[2]) * tip, 0.0).max())
            if h <= 0:
                h = remaining
                if rho > 0:
                    h = min(h, 1.0 / rho)
                if vmax > 0:
                    h = min(h, etol / vmax)
                if wmax > 0:
                    h = min(h, etol / wmax)
            fresh = False
        dt, which = h, 2
        if remaining <= dt:
            dt, which = remaining, 0
        if vmax > 0 and step / vmax < dt:
            dt, which = step / vmax, 1
        if wmax > 0 and step / wmax < dt:
            dt, which = step / wmax, 1
        s = rkc_stages(dt, rho)
        if s > S_MAX:
            s, which = S_MAX, 3
            dt = ((S_MAX - 1.0) ** 2 - 1.0) / (1.54 * RHO_MARGIN * rho)
        coef = rkc_coefficients(s)
        d2 = np.zeros((3, n))
        d1 = coef[2, 1] * dt * f0
        exc, excv = place(d1)
        flip, flipv = np.zeros(n, bool), np.zeros(n, bool)
        for jj in range(2, s + 1):
            f, _, _, _ = _velocities_ref(state, params, box, held)
            n_evals += 1
            flip |= f[2] * f0[2] < 0
            flipv |= f[0] * f0[0] + f[1] * f0[1] < 0
            mu, nu, mus, ajm1 = coef[0, jj], coef[1, jj], coef[2, jj] * dt, coef[3, jj]
            d1, d2 = mu * d1 + nu * d2 + mus * (f - ajm1 * f0), d1
            a, b = place(d1)
            exc, excv = np.maximum(exc, a), np.maximum(excv, b)
        fs, hs, ncs, rhos = _velocities_ref(state, params, box, held)
        n_evals += 1
        n_steps += 1
        s_most = max(s_most, s)
        flip |= fs[2] * f0[2] < 0
        flipv |= fs[0] * f0[0] + fs[1] * f0[1] < 0
        est = rkc_error_estimate(dt, f0, fs, d1)
        er = np.hypot(est[0], est[1])
        er = np.where(capv < 0, np.where(flipv, np.minimum(er, excv), er), 0.0)
        ew = tip * np.abs(est[2])
        ew = np.where(cap < 0, np.where(flip, np.minimum(ew, tip * exc), ew), 0.0)
        e = np.where(moving, er + ew, 0.0)
        err = float(np.sqrt((e * e).sum() / n_act)) / etol if n_act else 0.0
        if err <= 1.0:
            fac = FAC_MAX if err == 0 else min(FAC_MAX, max(FAC_MIN, FAC_SAFE * err ** (-1 / 3)))
            if rejected:
                fac = min(fac, 1.0)
            hn = dt * fac
            if which in (0, 1):
                hn = max(hn, h)
            h, rejected = hn, False
            t = t_span if which == 0 else t + dt
            limits[which] += 1
            dts.append(dt)
            cap, capv = bracket(cap, capv, flip & moving, flipv & moving, exc, excv)
            q0 = np.stack([state.x.copy(), state.y.copy(), state.theta.copy()])
            f0, hmax, nc, rho = fs, hs, ncs, rhos
            hmax_all = max(hmax_all, hmax)
            fresh = True
        else:
            n_rej += 1
            rejected = True
            h = dt * max(FAC_MIN, min(FAC_SAFE, FAC_SAFE * err ** (-1 / 3)))
            place(np.zeros((3, n)))
    state.x[:], state.y[:], state.theta[:] = q0
    chat[0], chat[1] = cap, capv
    info = RelaxInfo(
        float(t), n_steps, n_evals, n_rej, 0, hmax_all, hmax, float(min(dts)) if dts else 0.0,
        float(max(dts)) if dts else 0.0, s_most, tuple(limits), float(h),
    )  # fmt: skip
    return state, info
