"""The compiled IPSO kernel: the swarm cost of a lane change and the IPSO loop (eqs. 19-23) in
one numba call, with a numpy path of the same semantics as its test oracle and fallback.

What it computes is exactly :func:`afep_sumo.core.ipso.optimise` applied to
:meth:`afep_sumo.core.planner.LaneChangeProblem.cost` (eq. 19 schedule, eq. 20 update, eq. 21
velocity clamp, absorbing walls, eq. 23 adaptive penalty with Deb's feasibility rules, early
stopping; the eq. 22 objective and the eq. 18 / gap constraints of the planner), so
:func:`optimise_problem` returns the same :class:`~afep_sumo.core.ipso.OptimiseResult`: the same
optimum to rounding (the compiled cost sums its terms in another order than numpy's matrix
product: about 1e-16 relative) and the same iteration count.

- **Kernels.** ``kernel="numba"``: the cost and the loop compiled with ``@njit(cache=True,
  error_model="numpy")`` (numpy's error model lets LLVM vectorise the divisions and square
  roots over the particles); the named parts of the cost and of the loop are inlined into them
  (``inline="always"``), so that each compiles as one function. ``kernel="numpy"``: the same
  loop in numpy on ``LaneChangeProblem.cost``. ``kernel="auto"``: numba when it imports and
  compiles, else numpy. A missing or broken numba never fails a plan: the first attempt to
  load it warns once per process (:class:`KernelFallbackWarning`, one line) and numpy is used
  from then on.
- **Random numbers.** The compiled loop cannot call a ``numpy.random.Generator``; the uniforms
  the loop can need (initial swarm, initial velocities, ``r1, r2`` of every iteration) are
  drawn with the given generator in numpy, in ``optimise``'s order, as one array, and passed
  in. When the loop stops early the generator is set back to where ``optimise`` would have left
  it (its state restored and advanced by the numbers used; re-drawn where the bit generator has
  no ``advance``), so a plan consumes the run's generator identically on both kernels and as
  ``optimise`` does: what follows a plan in a run does not depend on the kernel.
- **The problem's arrays.** :func:`pack_problem` reads the arrays the problem prepared for its
  own fast path (``_Bx``: the map from the 14 powers of ``[T, v_end, r]`` to the per-sample
  profiles, curvature index and gap terms; ``_g_vmat``; the row scales and offsets; the curvature
  table; the objective's constants) and stores each row block with only its structural non-zero
  columns (3 or 6 of 14). Nothing of the problem's set-up is repeated here. A problem whose
  layout the kernel does not know raises :class:`KernelUnsupported` in :func:`pack_problem`, and
  :func:`optimise_problem` then runs the numpy kernel on it (with the one-line warning).
- **Cache.** ``cache=True`` writes the compiled code next to this file (``__pycache__``) or,
  where that is not writable (an installed package), numba's user-wide cache directory
  (``NUMBA_CACHE_DIR`` if set). When no location is writable the kernel caches under the
  system temporary directory. A batch worker compiles or loads the cache once per process, on
  its first plan or on :func:`warm_up`.

No SUMO import; numba is imported lazily, on the first use of the numba kernel.
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
import time
import warnings
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from afep_sumo.core.dynamics import STANDSTILL_MPS
from afep_sumo.core.ipso import (
    CLERC,
    EarlyStop,
    OptimiseResult,
    OptimiseStatus,
    PSOConstants,
    Swarm,
    check_swarm_arguments,
    ipso_schedule,
)
from afep_sumo.core.params import Kernel, PlannerParams

__all__ = [
    "KERNELS",
    "KernelFallbackWarning",
    "KernelUnsupported",
    "PackedProblem",
    "compiled_cost",
    "kernel_info",
    "numba_available",
    "optimise_problem",
    "pack_problem",
    "resolve_kernel",
    "warm_up",
]

FloatArray = NDArray[np.float64]

#: Accepted values of ``kernel``.
KERNELS: tuple[str, ...] = tuple(Kernel)

_N_POWERS = 14  # columns of planner._powers: T^-2, T^-1, 1, T, T^2, v T^-1, v, v T, r .., r v ..
_WIDE = 6  # non-zero columns of the s-type blocks (s_dot, s_ddot, curvature index, gap terms)
_NARROW = 3  # non-zero columns of the d-type blocks (d, d_dot, d_ddot, lateral offsets)
_N_FPAR = 20
_STATUS = (OptimiseStatus.MAX_ITERATIONS, OptimiseStatus.CONVERGED, OptimiseStatus.TARGET)


class KernelFallbackWarning(RuntimeWarning):
    """The numba kernel is not available (or not for this problem): numpy is used."""


class KernelUnsupported(ValueError):
    """The problem's prepared arrays do not have the layout the compiled kernel reads."""


# ----------------------------------------------------------------------------- packing
class PackedProblem(NamedTuple):
    """A :class:`~afep_sumo.core.planner.LaneChangeProblem`'s arrays in the kernel's layout.

    Attributes
    ----------
    coef : ndarray of shape (6 + 2 J, n, 6)
        Per row block (``d, d_dot, d_ddot, s_dot, s_ddot``, curvature term, J gap-linear
        terms, J lateral offsets) and sample, the coefficients of its non-zero power columns.
    cols : ndarray of shape (6 + 2 J, 6), int64
        Those columns (``0..13``; unused slots have coefficient 0).
    gmat : ndarray of shape (J, 3)
        Per neighbour: the coefficient of ``v`` in the lead term, of ``T v`` and of ``T`` in
        the term under ``|.|`` (``LaneChangeProblem._g_vmat``).
    ktab : ndarray of shape (2, N)
        Curvature table: slope and intercept per cell (zeros when the curvature is constant).
    rows : ndarray of shape (2, 8 + J)
        Row scale and offset of the reduced maxima.
    fpar : ndarray of shape (20,)
        Scalars, see :func:`pack_problem`.
    lower, upper : ndarray of shape (3,)
        The box.
    """

    coef: FloatArray
    cols: NDArray[np.int64]
    gmat: FloatArray
    ktab: FloatArray
    rows: FloatArray
    fpar: FloatArray
    lower: FloatArray
    upper: FloatArray


def pack_problem(prob: Any) -> PackedProblem:
    """The kernel's view of a :class:`~afep_sumo.core.planner.LaneChangeProblem`.

    Reads the arrays the problem prepared in ``_prepare_fast_path`` (see the module docstring)
    and checks their layout; raises :class:`KernelUnsupported` when it is not the one the kernel
    evaluates (then use the numpy kernel).

    ``fpar``: ``[constant curvature (0/1), kappa_0, last table index, v_floor, atan scale of the
    slip and steer rows (2), 1/limit of those rows (2), steer relative to the road (0/1),
    wheelbase^2, j1, v0, v_ref, a0/12, duration weight, end-speed weight, the four eq. 22 row
    weights]``.
    """
    if getattr(prob, "_arc", False):
        raise KernelUnsupported('planner.lateral_profile = "arc" has no compiled kernel')
    try:
        n = prob.n_samples
        nj = prob.n_neighbours
        Bx = prob._Bx
        R = prob._n_rows
        lower = prob.lower
        upper = prob.upper
        C = prob._g_vmat if nj else np.zeros((0, 3))
        scale, off = prob._row_scale, prob._row_off
        asx, adiv, wv = prob._atan_scale_x, prob._atan_div, prob._wv
        kr_const = prob._kr_const
        fpar = np.array([
            0.0, 0.0, 0.0, prob.v_floor, asx[0, 0], asx[1, 0], adiv[0, 0], adiv[1, 0],
            1.0 if prob._steer_road else 0.0, prob._wb2, prob._j1, prob.v0, prob.v_ref,
            prob._j1_a0, prob._j_dur, prob._j_speed, wv[0], wv[1], wv[2], wv[3]])
        if kr_const is None:
            ktab = np.empty((2, prob._k_dtab.size))
            ktab[0] = prob._k_dtab
            ktab[1] = prob._k_icpt
            fpar[2] = prob._k_imax
        else:
            ktab = np.array([[0.0], [kr_const]])  # one cell: slope 0, intercept kappa_0
            fpar[0] = 1.0
            fpar[1] = kr_const
        nb = 6 + 2 * nj
        ok = (Bx.shape == (nb * n, _N_POWERS) and Bx.dtype == np.float64 and R == 8 + nj
              and lower.shape == (3,) and upper.shape == (3,) and C.shape == (2 * nj, 3)
              and scale.shape == (R, 1) and off.shape == (R, 1) and wv.shape == (4,))
    except (AttributeError, IndexError, TypeError) as exc:
        raise KernelUnsupported(f"not the LaneChangeProblem layout the kernel reads: "
                                f"{type(exc).__name__}: {exc}") from None
    if not ok:
        raise KernelUnsupported(f"unexpected layout: _Bx {getattr(Bx, 'shape', None)} for {n} "
                                f"samples and {nj} neighbours, {R} rows")
    coef = np.empty((nb, n, _WIDE))
    cols = np.empty((nb, _WIDE), dtype=np.int64)
    gmat = np.empty((nj, 3))
    rows = np.empty((2, R))
    rows[0] = scale[:, 0]
    rows[1] = off[:, 0]
    bad = _pack_blocks(np.ascontiguousarray(Bx), nj, coef, cols,
                       np.ascontiguousarray(C, dtype=float), gmat)
    if bad >= 0:
        raise KernelUnsupported(f"row block {bad} of _Bx uses more power columns than the "
                                "kernel reads" if bad < nb else
                                "unexpected layout of the gap speed terms (_g_vmat)")
    lower = np.ascontiguousarray(lower, dtype=float)
    upper = np.ascontiguousarray(upper, dtype=float)
    return PackedProblem(coef, cols, gmat, ktab, rows, fpar, lower, upper)


# ----------------------------------------------------------------------------- the kernel
# Plain Python functions, compiled by numba on first use (_compiled). Written for LLVM's loop
# vectoriser: the particle index is the innermost loop of every loop nest, without branches
# (conditional expressions become selects), and the particle count is padded to a multiple of
# 8 so that no scalar remainder loop runs. The swarm cost and the loop are each a short
# function calling named parts, one job each, which numba inlines (_INLINE).

def _pmax(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagates)."""
    return a if (a >= b) | (a != a) else b


def _pack_blocks(Bx, nj, coef, cols, C, gmat):  # pragma: no cover - compiled
    """Per row block of ``Bx`` ((6 + 2 J) n, 14): its non-zero columns (ascending, padded
    with column 2 at coefficient 0) into ``cols`` and their coefficients into ``coef``; the
    structural non-zeros of ``C = _g_vmat`` (2 J, 3) into ``gmat`` (J, 3). Returns the first
    block with more than its width of non-zero columns, ``6 + 2 J`` when ``C`` has non-zeros
    elsewhere, or -1."""
    nb, n, wide = coef.shape
    for g in range(nj):
        if C[g, 1] != 0.0 or C[g, 2] != 0.0 or C[nj + g, 0] != 0.0:
            return nb
        gmat[g, 0] = C[g, 0]
        gmat[g, 1] = C[nj + g, 1]
        gmat[g, 2] = C[nj + g, 2]
    for b in range(nb):
        width = 3 if (b < 3 or b >= 6 + nj) else wide
        c = 0
        for p in range(Bx.shape[1]):
            used = False
            for j in range(n):
                if Bx[b * n + j, p] != 0.0:
                    used = True
                    break
            if used:
                if c >= width:
                    return b
                cols[b, c] = p
                for j in range(n):
                    coef[b, j, c] = Bx[b * n + j, p]
                c += 1
        for q in range(c, wide):
            cols[b, q] = 2
            for j in range(n):
                coef[b, j, q] = 0.0
    return -1


def _powers(X, pc):  # pragma: no cover
    """The 14 powers of ``[T, v_end, r]`` of every candidate (planner._powers) into ``pc``
    (14, Kp); the padding columns ``k >= K`` repeat candidate 0."""
    K = X.shape[0]
    for k in range(pc.shape[1]):
        kk = k if k < K else 0
        T = X[kk, 0]
        v = X[kk, 1]
        r = X[kk, 2]
        it = 1.0 / T
        pc[0, k] = it * it
        pc[1, k] = it
        pc[2, k] = 1.0
        pc[3, k] = T
        pc[4, k] = T * T
        pc[5, k] = v * it
        pc[6, k] = v * 1.0
        pc[7, k] = v * T
        pc[8, k] = r * it
        pc[9, k] = r * 1.0
        pc[10, k] = r * T
        pc[11, k] = r * pc[5, k]
        pc[12, k] = r * pc[6, k]
        pc[13, k] = r * pc[7, k]


def _row_blocks(coef, cols, pc, j, A):  # pragma: no cover
    """Every row block at sample ``j``: ``A[b] = coef[b, j] . pc[cols[b]]`` (3 terms for the
    d-type blocks, 6 for the s-type ones; see :class:`PackedProblem`)."""
    nb = coef.shape[0]
    nj = (nb - 6) // 2
    Kp = pc.shape[1]
    for b in range(nb):
        c0 = coef[b, j, 0]
        c1 = coef[b, j, 1]
        c2 = coef[b, j, 2]
        p0 = pc[cols[b, 0]]
        p1 = pc[cols[b, 1]]
        p2 = pc[cols[b, 2]]
        ab = A[b]
        if b < 3 or b >= 6 + nj:
            for k in range(Kp):
                ab[k] = c0 * p0[k] + c1 * p1[k] + c2 * p2[k]
        else:
            c3 = coef[b, j, 3]
            c4 = coef[b, j, 4]
            c5 = coef[b, j, 5]
            p3 = pc[cols[b, 3]]
            p4 = pc[cols[b, 4]]
            p5 = pc[cols[b, 5]]
            for k in range(Kp):
                ab[k] = (c0 * p0[k] + c1 * p1[k] + c2 * p2[k] + c3 * p3[k] + c4 * p4[k]
                         + c5 * p5[k])


def _curvature(a5, ktab, imax, krs):  # pragma: no cover
    """The reference curvature at each candidate's curvature index ``a5`` into ``krs``: a
    table look-up (a gather, kept out of :func:`_limit_maxima`'s loop, which LLVM then
    vectorises); constant curvature: one cell of slope 0."""
    dtab = ktab[0]
    icpt = ktab[1]
    for k in range(krs.size):
        x5 = a5[k]
        idx = x5 if x5 <= imax else imax  # NaN -> imax: never outside the table
        idx = idx if idx >= 0.0 else 0.0
        i0 = int(idx)
        krs[k] = dtab[i0] * idx + icpt[i0]


def _limit_maxima(A, krs, const_k, steer_road, wb2, M, vs):  # pragma: no cover
    """One sample of the eight limit rows: from the row blocks ``A`` and the curvature
    ``krs``, the running maxima ``M[0..7]`` (lateral acceleration, yaw rate, curvature,
    steer, acceleration, deceleration, speed, reverse ``-s_dot``) and the speed ``vs``."""
    ad, aw, awd, asd, asdd, a5 = A[0], A[1], A[2], A[3], A[4], A[5]
    m0, m1, m2, m3, m4, m5, m6, m7 = M[0], M[1], M[2], M[3], M[4], M[5], M[6], M[7]
    for k in range(vs.size):
        # branch-free (selects), so that LLVM vectorises the loop over the particles
        d = ad[k]
        w = aw[k]
        wd = awd[k]
        sd = asd[k]
        x5 = a5[k]
        kr = krs[k]
        om = x5 if const_k else 1.0 - kr * d
        u = sd * om
        krsd = kr * sd
        u_dot = asdd[k] * om - krsd * w
        dsq = u * u + w * w
        dsq = dsq if (dsq >= 1e-12) | (dsq != dsq) else 1e-12
        v = np.sqrt(dsq)
        yaw = (u * wd - w * u_dot) / dsq + krsd
        bb = kr / om
        kap = yaw / v
        # at rest: the road's (a changed dynamics.STANDSTILL_MPS needs the cache cleared)
        kap = kap if v >= STANDSTILL_MPS else bb
        st = (kap - bb) / (kap * bb * wb2 + 1.0) if steer_road else kap
        at = (u * u_dot + w * wd) / v
        x = abs(v * yaw)
        m0[k] = x if (x >= m0[k]) | (x != x) else m0[k]
        x = abs(yaw)
        m1[k] = x if (x >= m1[k]) | (x != x) else m1[k]
        x = abs(kap)
        m2[k] = x if (x >= m2[k]) | (x != x) else m2[k]
        x = abs(st)
        m3[k] = x if (x >= m3[k]) | (x != x) else m3[k]
        m4[k] = at if (at >= m4[k]) | (at != at) else m4[k]
        x = -at
        m5[k] = x if (x >= m5[k]) | (x != x) else m5[k]
        m6[k] = v if (v >= m6[k]) | (v != v) else m6[k]
        x = -sd
        m7[k] = x if (x >= m7[k]) | (x != x) else m7[k]
        vs[k] = v


def _gap_maxima(A, gmat, Tr, vs, M):  # pragma: no cover
    """One sample of the gap rows: per neighbour ``g``, the running maximum ``M[8 + g]`` of
    its gap-linear term plus the speed terms ``gmat[g]`` (-1e3 while the ego is not beside
    the neighbour's lane, ``|lateral offset| >= 1``)."""
    nj = gmat.shape[0]
    for g in range(nj):
        lead = gmat[g, 0]
        hv = gmat[g, 1]
        ht = gmat[g, 2]
        lin = A[6 + g]
        lat = A[6 + nj + g]
        mg = M[8 + g]
        for k in range(vs.size):
            v = vs[k]
            T = Tr[k]
            qv = (lead * v + abs(hv * (v * T) + ht * T)) + lin[k]
            qv = -1e3 if abs(lat[k]) >= 1.0 else qv
            mg[k] = qv if (qv >= mg[k]) | (qv != qv) else mg[k]


def _objective_rows(X, M, rows, fpar, J, G):  # pragma: no cover
    """From the maxima ``M``: the eq. 22 objective ``J`` (duration, end speed and the four
    weighted comfort rows) and the scaled, offset rows ``G`` (the slip and steer rows through
    their atan, the gap rows floored at -1); NaN becomes +inf."""
    R = G.shape[1]
    vfl = fpar[3]
    sc = rows[0]
    off = rows[1]
    for k in range(X.shape[0]):
        T = X[k, 0]
        v = X[k, 1]
        r = X[k, 2]
        mean_v = 0.5 * (fpar[11] * (1.0 + r) + v * (1.0 - r))
        jk = abs(T * (mean_v - fpar[12] + fpar[13] * T)) * fpar[10]
        jk += fpar[14] * T
        jk += fpar[15] * abs(v - fpar[12])
        q0 = M[0, k]
        q1 = _pmax(q0, vfl * M[1, k])
        q0 = q0 * sc[0]
        q1 = q1 * sc[1]
        q2 = np.arctan(M[2, k] * sc[2] * fpar[4]) * fpar[6]
        q3 = np.arctan(M[3, k] * sc[3] * fpar[5]) * fpar[7]
        jk += fpar[16] * q0 + fpar[17] * q1 + fpar[18] * q2 + fpar[19] * q3
        J[k] = np.inf if jk != jk else jk
        G[k, 0] = q0 + off[0]
        G[k, 1] = q1 + off[1]
        G[k, 2] = q2 + off[2]
        G[k, 3] = q3 + off[3]
        for q in range(4, 8):
            G[k, q] = M[q, k] * sc[q] + off[q]
        for q in range(8, R):
            G[k, q] = _pmax(M[q, k] * sc[q] + off[q], -1.0)
        for q in range(R):
            gq = G[k, q]
            G[k, q] = np.inf if gq != gq else gq


def _swarm_cost(X, coef, cols, gmat, ktab, rows, fpar, pc, A, M, J, G):  # pragma: no cover
    """``J`` (K,), ``G`` (K, 8 + J) of the swarm ``X`` (K, 3); the same values as
    ``LaneChangeProblem.cost`` (numba; work arrays ``pc`` (14, Kp), ``A`` (6 + 2 J, Kp),
    ``M`` (8 + J + 2, Kp) with ``Kp >= K`` a multiple of 8): the powers of the candidates,
    then per sample the row blocks, the curvature, the limit and gap maxima, then the
    objective and the rows."""
    R = 8 + gmat.shape[0]
    const_k = fpar[0] != 0.0
    imax = fpar[2]
    steer_road = fpar[8] != 0.0
    wb2 = fpar[9]
    _powers(X, pc)
    for q in range(R):
        for k in range(pc.shape[1]):
            M[q, k] = -np.inf
    vs = M[R]
    krs = M[R + 1]
    for j in range(coef.shape[1]):
        _row_blocks(coef, cols, pc, j, A)
        _curvature(A[5], ktab, imax, krs)
        _limit_maxima(A, krs, const_k, steer_road, wb2, M, vs)
        _gap_maxima(A, gmat, pc[3], vs, M)
    _objective_rows(X, M, rows, fpar, J, G)


def _cost_entry(X, coef, cols, gmat, ktab, rows, fpar):  # pragma: no cover
    """``(J, G)`` of a swarm, allocating its outputs and work (numba)."""
    K = X.shape[0]
    Kp = max(8, ((K + 7) // 8) * 8)
    nj = gmat.shape[0]
    pc = np.empty((_N_POWERS, Kp))
    A = np.empty((6 + 2 * nj, Kp))
    M = np.empty((10 + nj, Kp))
    J = np.empty(K)
    G = np.empty((K, 8 + nj))
    _swarm_cost(X, coef, cols, gmat, ktab, rows, fpar, pc, A, M, J, G)
    return J, G


def _penalty(G, i, L):  # pragma: no cover
    """Deb's key of an infeasible particle: its violations weighted by eq. 23's ``L``."""
    s = 0.0
    for q in range(G.shape[1]):
        x = G[i, q]
        s += (x if x > 0.0 else 0.0) * L[q]
    return s


def _argmin(a):  # pragma: no cover
    """np.argmin: the first minimum, or the first NaN."""
    best = a[0]
    ib = 0
    if best != best:
        return 0
    for i in range(1, a.size):
        x = a[i]
        if x != x:
            return i
        if x < best:
            best = x
            ib = i
    return ib


def _best_index(pJ, pkey, pfeas, n_pfeas, tmp):  # pragma: no cover
    """The global best by Deb's rules: the cheapest feasible personal best, else the least
    penalised one (``tmp``: work of size n)."""
    n = pJ.size
    if n_pfeas == n:
        return _argmin(pJ)
    if n_pfeas > 0:
        for i in range(n):
            tmp[i] = pJ[i] if pfeas[i] else np.inf
        return _argmin(tmp)
    return _argmin(pkey)


def _init_swarm(lo, hi, vmax, U, X, V):  # pragma: no cover
    """The initial swarm from the first ``2 n d`` uniforms (``optimise``'s order): positions
    uniform in the box, velocities uniform in ``[-vmax, vmax]``."""
    n, d = X.shape
    nd = n * d
    for i in range(n):
        for q in range(d):
            X[i, q] = lo[q] + (hi[q] - lo[q]) * U[i * d + q]
            V[i, q] = -vmax[q] + 2.0 * vmax[q] * U[nd + i * d + q]


def _move(X, V, PB, gb, U, base, w, c1, c2, vmax, lo, hi):  # pragma: no cover
    """Velocity and position update: eq. 20 (``r1, r2`` from ``U[base:base + 2 n d]``) with
    eq. 21's clamp, then the absorbing walls (a particle stopped by a wall loses its speed)."""
    n, d = X.shape
    nd = n * d
    for i in range(n):
        for q in range(d):
            x = X[i, q]
            r1 = U[base + i * d + q] * c1
            r2 = U[base + nd + i * d + q] * c2
            v = V[i, q] * w
            v = v + (PB[i, q] - x) * r1
            v = v + (gb[q] - x) * r2
            vm = vmax[q]
            v = v if v <= vm else vm
            v = v if v >= -vm else -vm
            xn = x + v
            xc = xn if xn <= hi[q] else hi[q]
            xc = xc if xc >= lo[q] else lo[q]
            X[i, q] = xc
            V[i, q] = v * (1.0 if xc == xn else 0.0)


def _violations(G, col, feas):  # pragma: no cover
    """Per row, the swarm's summed violation (``max(G, 0)``) into ``col``; per particle,
    feasibility (no row violated) into ``feas``. Returns whether any particle violates."""
    n, m = G.shape
    any_viol = False
    for q in range(m):
        col[q] = 0.0
    for i in range(n):
        rs = 0.0
        for q in range(m):
            x = G[i, q]
            x = x if x > 0.0 else 0.0
            rs += x
            col[q] += x
        feas[i] = rs == 0.0
        if rs > 0.0:
            any_viol = True
    return any_viol


def _weights(col, L):  # pragma: no cover
    """Eq. 23's adaptive weights: each row's share of the summed violation (0 without any)."""
    tot = 0.0
    for q in range(col.size):
        tot += col[q]
    for q in range(col.size):
        L[q] = col[q] / tot if tot > 0.0 else 0.0


def _init_bests(X, J, G, feas, L, key, PB, pJ, pG, pkey, pfeas):  # pragma: no cover
    """Deb's keys of the initial swarm (``J`` if feasible, else the penalty), which is also
    its personal bests."""
    n, d = X.shape
    for i in range(n):
        key[i] = J[i] if feas[i] else _penalty(G, i, L)
        for q in range(d):
            PB[i, q] = X[i, q]
        pJ[i] = J[i]
        pkey[i] = key[i]
        pfeas[i] = feas[i]
        for q in range(G.shape[1]):
            pG[i, q] = G[i, q]


def _mark_better(J, G, feas, key, pJ, pG, pfeas, pkey, L, n_pfeas, any_viol,
                 better):  # pragma: no cover
    """Deb's rules for the personal bests: ``better[i]`` 1.0 where particle ``i``'s new point
    replaces its personal best, else 0.0. Sets the new points' keys and, when some point
    violates (eq. 23's weights ``L`` then changed), re-keys the infeasible personal bests."""
    n = J.size
    if any_viol:
        for i in range(n):
            key[i] = J[i] if feas[i] else _penalty(G, i, L)
        if n_pfeas < n:
            for i in range(n):
                pkey[i] = pJ[i] if pfeas[i] else _penalty(pG, i, L)
        for i in range(n):
            b = (feas[i] and not pfeas[i]) or (feas[i] == pfeas[i] and key[i] < pkey[i])
            better[i] = 1.0 if b else 0.0
    else:
        for i in range(n):
            feas[i] = True
            key[i] = J[i]
            b = J[i] < pkey[i] or not pfeas[i]
            better[i] = 1.0 if b else 0.0


def _replace_bests(X, J, G, feas, key, better, PB, pJ, pG, pkey, pfeas):  # pragma: no cover
    """Personal best update: the marked particles' new points become their personal bests;
    returns how many did."""
    n, d = X.shape
    n_better = 0
    for i in range(n):
        if better[i] != 0.0:
            n_better += 1
            for q in range(d):
                PB[i, q] = X[i, q]
            for q in range(G.shape[1]):
                pG[i, q] = G[i, q]
            pJ[i] = J[i]
            pkey[i] = key[i]
            pfeas[i] = feas[i]
    return n_better


def _global_best(PB, pJ, pkey, pfeas, tmp, gb):  # pragma: no cover
    """Global best update: the best personal best's index (returned) and position (``gb``),
    and the number of feasible personal bests."""
    n_pfeas = 0
    for i in range(pJ.size):
        if pfeas[i]:
            n_pfeas += 1
    g = _best_index(pJ, pkey, pfeas, n_pfeas, tmp)
    for q in range(gb.size):
        gb[q] = PB[g, q]
    return g, n_pfeas


def _stall(new, stall, best_feasible, tol):  # pragma: no cover
    """Early stop's count: the iterations since the best feasible cost last improved by more
    than ``tol`` (relative); returns the count and the best feasible cost so far."""
    if best_feasible == np.inf or (best_feasible - new > tol * max(abs(best_feasible), 1e-12)):
        stall = 0
    else:
        stall += 1
    return stall, min(best_feasible, new)


def _ipso_loop(coef, cols, gmat, ktab, rows, fpar, lo, hi, vmax, U, sched, n, n_iter,
               patience, tol, scale, stop_cost):  # pragma: no cover
    """ipso.optimise on the packed problem, uniforms ``U`` and schedule ``sched`` (numba).

    Returns ``(x, cost, feasible, constraints, iterations, history, status)`` with status 0
    max_iterations, 1 converged, 2 target reached (``stop_cost``)."""
    d = lo.size
    nj = gmat.shape[0]
    m = 8 + nj
    Kp = max(8, ((n + 7) // 8) * 8)
    pc = np.empty((_N_POWERS, Kp))
    A = np.empty((6 + 2 * nj, Kp))
    Mw = np.empty((10 + nj, Kp))
    X = np.empty((n, d))
    V = np.empty((n, d))
    J = np.empty(n)
    G = np.empty((n, m))
    PB = np.empty((n, d))
    gb = np.empty(d)
    pJ = np.empty(n)
    pG = np.empty((n, m))
    pfeas = np.empty(n, dtype=np.bool_)
    feas = np.empty(n, dtype=np.bool_)
    pkey = np.empty(n)
    key = np.empty(n)
    tmp = np.empty(n)
    col = np.empty(m)
    L = np.empty(m)
    history = np.empty(n_iter + 1)
    _init_swarm(lo, hi, vmax, U, X, V)
    _swarm_cost(X, coef, cols, gmat, ktab, rows, fpar, pc, A, Mw, J, G)
    _violations(G, col, feas)
    _weights(col, L)
    _init_bests(X, J, G, feas, L, key, PB, pJ, pG, pkey, pfeas)
    g, n_pfeas = _global_best(PB, pJ, pkey, pfeas, tmp, gb)
    history[0] = pJ[g] if pfeas[g] else pJ[g] + scale * pkey[g]
    status = 0
    stall = 0
    best_feasible = pJ[g] if pfeas[g] else np.inf
    it = 0
    n_run = n_iter
    if pfeas[g] and pJ[g] <= stop_cost:
        status = 2
        n_run = 0
    for it in range(1, n_run + 1):
        _move(X, V, PB, gb, U, 2 * n * d * it, sched[it - 1, 0], sched[it - 1, 1],
              sched[it - 1, 2], vmax, lo, hi)
        _swarm_cost(X, coef, cols, gmat, ktab, rows, fpar, pc, A, Mw, J, G)
        any_viol = _violations(G, col, feas)
        if any_viol:
            _weights(col, L)  # from the current swarm
        _mark_better(J, G, feas, key, pJ, pG, pfeas, pkey, L, n_pfeas, any_viol, tmp)
        if _replace_bests(X, J, G, feas, key, tmp, PB, pJ, pG, pkey, pfeas):
            g, n_pfeas = _global_best(PB, pJ, pkey, pfeas, tmp, gb)
        history[it] = pJ[g] if pfeas[g] else pJ[g] + scale * pkey[g]
        if pfeas[g] and pJ[g] <= stop_cost:
            status = 2
            break
        if patience > 0 and pfeas[g]:
            stall, best_feasible = _stall(pJ[g], stall, best_feasible, tol)
            if stall >= patience:
                status = 1
                break
    return (PB[g].copy(), pJ[g], bool(pfeas[g]), pG[g].copy(), it, history[:it + 1].copy(),
            status)


# ----------------------------------------------------------------------------- loading numba
#: The plain Python functions that _compiled() replaces by their numba dispatchers (numba
#: resolves the globals a compiled function calls when it compiles it).
_PY_FUNCS: dict[str, Any] = {f.__name__: f for f in (
    _pmax, _pack_blocks, _powers, _row_blocks, _curvature, _limit_maxima, _gap_maxima,
    _objective_rows, _swarm_cost, _cost_entry, _penalty, _argmin, _best_index, _init_swarm,
    _move, _violations, _weights, _init_bests, _mark_better, _replace_bests, _global_best,
    _stall, _ipso_loop)}

#: The named parts of _swarm_cost and _ipso_loop: numba inlines them into their caller (its IR,
#: before LLVM), so that the caller compiles to the code of one function. Called as separate
#: functions, LLVM does not vectorise _limit_maxima's loop over the particles (its fourteen
#: arrays arrive as unrelated pointers) and a 30 x 50 plan takes about 1.6 times as long.
_INLINE = frozenset({
    "_powers", "_row_blocks", "_curvature", "_limit_maxima", "_gap_maxima", "_objective_rows",
    "_init_swarm", "_move", "_violations", "_weights", "_init_bests", "_mark_better",
    "_replace_bests", "_global_best", "_stall"})


@dataclass(frozen=True)
class _Compiled:
    cost: Any  # dispatcher of _cost_entry
    loop: Any  # dispatcher of _ipso_loop
    numba_version: str
    cache_dir: str
    load_s: float


def _jit_all(numba: Any) -> str:
    """Replace the kernel functions by numba dispatchers; returns where their cache goes."""
    cache_dir = ""
    g = globals()
    for name, fn in _PY_FUNCS.items():
        opts: dict[str, Any] = {"cache": True, "error_model": "numpy"}
        if name in _INLINE:
            opts["inline"] = "always"
        try:
            g[name] = numba.njit(**opts)(fn)
        except RuntimeError as exc:
            # "cannot cache function ...: no locator available": neither this package's
            # __pycache__ nor numba's user cache directory is writable
            if "cache" not in str(exc) or numba.config.CACHE_DIR:
                raise
            numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(),
                                                  f"afep-sumo-numba-{os.getuid()}")
            g[name] = numba.njit(**opts)(fn)
    try:
        cache_dir = str(g["_ipso_loop"].stats.cache_path)
    except AttributeError:  # pragma: no cover - other numba versions
        cache_dir = ""
    return cache_dir


def _smoke_problem() -> PackedProblem:
    """A tiny packed problem (2 samples, 1 neighbour, curvature table) of the real types."""
    n, nb = 2, 8
    coef = np.zeros((nb, n, _WIDE))
    coef[:, :, 0] = 0.1
    coef[3, :, 0] = 1.0  # s_dot
    cols = np.full((nb, _WIDE), 2, dtype=np.int64)
    fpar = np.zeros(_N_FPAR)
    fpar[2] = 1.0 - 1e-9
    return PackedProblem(coef, cols, np.zeros((1, 3)), np.full((2, 2), 0.01),
                         np.ones((2, 9)), fpar, np.array([1.0, 0.0, 0.0]),
                         np.array([2.0, 1.0, 0.5]))


def _raise_interrupt(exc: SystemError) -> None:
    """Re-raise the Ctrl-C (or SIGTERM, as the command line's ``Terminated``) hidden in ``exc``.

    A signal handler that raises while numba's dispatcher runs Python code of its own leaves
    CPython's ``SystemError("... returned a result with an exception set")``, with the handler's
    exception as its cause (through one or more such SystemErrors). Without this a Ctrl-C or a
    cluster's SIGTERM during a plan would read as a failed run instead of an interrupt."""
    cause: BaseException | None = exc.__cause__
    for _ in range(16):  # a chain of causes is finite; the bound only guards a cycle
        if cause is None:
            return
        if isinstance(cause, KeyboardInterrupt):
            raise cause from None
        cause = cause.__cause__


def _run_compiled(comp: _Compiled, pp: PackedProblem, vmax: FloatArray, U: FloatArray,
                  sched: FloatArray, n: int, n_iter: int, patience: int, tol: float,
                  scale: float, stop_cost: float) -> tuple:
    try:
        return comp.loop(pp.coef, pp.cols, pp.gmat, pp.ktab, pp.rows, pp.fpar, pp.lower,
                         pp.upper, vmax, U, sched, n, n_iter, patience, tol, scale, stop_cost)
    except SystemError as exc:
        _raise_interrupt(exc)
        raise


@functools.lru_cache(maxsize=1)
def _compiled() -> _Compiled | None:
    """The numba kernel, compiled or loaded from the cache once per process; None (after one
    warning) when numba is missing or broken."""
    t0 = time.perf_counter()
    try:
        import numba  # deferred: optional extra [fast], seconds to import

        cache_dir = _jit_all(numba)
        comp = _Compiled(globals()["_cost_entry"], globals()["_ipso_loop"],
                         str(numba.__version__), cache_dir, 0.0)
        # compile (or load) now, so that a broken installation shows here and not in a plan
        pp = _smoke_problem()
        U = np.full(3 * 3 * 2 * 3, 0.5)
        res = _run_compiled(comp, pp, np.full(3, 0.1), U, np.ones((2, 3)), 3, 2, 1, 1e-6,
                            100.0, -math.inf)
        comp.cost(np.array([[1.5, 0.5, 0.1]]), pp.coef, pp.cols, pp.gmat, pp.ktab, pp.rows,
                  pp.fpar)
        globals()["_pack_blocks"](np.ones((16, _N_POWERS)), 1, np.zeros((8, 2, _WIDE)),
                                  np.empty((8, _WIDE), dtype=np.int64), np.zeros((2, 3)),
                                  np.zeros((1, 3)))
        if not np.all(np.isfinite(res[0])):
            raise RuntimeError("the compiled kernel returned a non-finite result")
    except Exception as exc:  # any failure of an optional accelerator: fall back, never fail
        if isinstance(exc, SystemError):
            _raise_interrupt(exc)  # but a Ctrl-C or SIGTERM during it is not a failure
        globals().update(_PY_FUNCS)
        msg = (str(exc).strip().splitlines() or [""])[0][:200]
        warnings.warn(f"afep-sumo: numba IPSO kernel unavailable ({type(exc).__name__}: "
                      f"{msg}); using the numpy kernel", KernelFallbackWarning, stacklevel=3)
        return None
    return _Compiled(comp.cost, comp.loop, comp.numba_version, cache_dir,
                     time.perf_counter() - t0)


def numba_available() -> bool:
    """True when the numba kernel imports and compiles (loads it on the first call)."""
    return _compiled() is not None


def resolve_kernel(kernel: str) -> str:
    """``"numba"`` or ``"numpy"``: the kernel that ``kernel`` selects on this machine.

    ``"auto"`` and ``"numba"`` give numba when it is usable, else numpy (with the one warning
    of the module docstring); ValueError for anything but :data:`KERNELS`.
    """
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}")
    if kernel == "numpy":
        return "numpy"
    return "numba" if _compiled() is not None else "numpy"


def warm_up(kernel: str = "auto") -> str:
    """Compile or load the kernel now (a batch worker calls this once at its start, so that
    its first plan does not pay for it); returns the kernel in use."""
    return resolve_kernel(kernel)


def kernel_info(kernel: str = "auto") -> dict[str, Any]:
    """What ``kernel`` resolves to, for reports: kernel, numba version, cache, load time."""
    use = resolve_kernel(kernel)
    comp = _compiled() if use == "numba" else None
    return {"kernel": use, "numba": comp.numba_version if comp else None,
            "cache_dir": comp.cache_dir if comp else None,
            "load_s": comp.load_s if comp else None}


_unsupported_warned: set[str] = set()


def _warn_unsupported(exc: KernelUnsupported) -> None:
    key = str(exc)
    if key not in _unsupported_warned:
        _unsupported_warned.add(key)
        warnings.warn(f"afep-sumo: numba IPSO kernel cannot read this problem ({exc}); using "
                      "the numpy kernel", KernelFallbackWarning, stacklevel=3)


# ----------------------------------------------------------------------------- numpy oracle
def _evaluate(cost: Any, X: FloatArray) -> tuple[FloatArray, FloatArray]:
    J, G = cost(X)
    if not math.isfinite(float(J.sum() + G.sum())):
        J = np.where(np.isnan(J), np.inf, J)
        G = np.where(np.isnan(G), np.inf, G)
    return J, G


def _ipso_numpy(cost: Any, lo: FloatArray, hi: FloatArray, vmax: FloatArray, U: FloatArray,
                sched: FloatArray, n: int, n_iter: int, patience: int, tol: float,
                scale: float, stop_cost: float) -> tuple:
    """:func:`afep_sumo.core.ipso.optimise`'s loop on the uniforms ``U`` (same order of
    operations, so the same floats) with the target stop of :func:`_ipso_loop`."""
    d = lo.size
    nd = n * d
    swarm = Swarm(cost, lo, hi, vmax, scale, U[:nd].reshape(n, d), U[nd:2 * nd].reshape(n, d))
    stop = EarlyStop(patience, tol, swarm.best_feasible_cost())
    status = 0
    it = 0
    n_run = n_iter
    if swarm.pfeas[swarm.g] and swarm.pJ[swarm.g] <= stop_cost:
        status, n_run = 2, 0
    for it in range(1, n_run + 1):
        w, c1, c2 = (float(c) for c in sched[it - 1])
        swarm.move(w, c1, c2, U[2 * nd * it:2 * nd * (it + 1)].reshape(2, n, d).copy())
        swarm.update_bests(*_evaluate(cost, swarm.X))
        g = swarm.g
        if swarm.pfeas[g] and swarm.pJ[g] <= stop_cost:
            status = 2
            break
        if stop.stalled(swarm):
            status = 1
            break
    g = swarm.g
    return (swarm.PB[0, g].copy(), float(swarm.pJ[g]), bool(swarm.pfeas[g]), swarm.pG[g].copy(),
            it, np.asarray(swarm.history), status)


# ----------------------------------------------------------------------------- entry points
def _schedule(params: PlannerParams, n_iter: int, adaptive: bool,
              constants: PSOConstants) -> FloatArray:
    """``(n_iter, 3)``: ``w, c1, c2`` of each update (eq. 19, as ``optimise`` evaluates it)."""
    if adaptive:
        return _schedule_table(n_iter, params.w_max, params.w_min, params.c1_start,
                               params.c1_end, params.c2_start, params.c2_end)
    return _constant_table(n_iter, constants.w, constants.c1, constants.c2)


@functools.lru_cache(maxsize=32)
def _schedule_table(n_iter: int, *coeffs: float) -> FloatArray:
    # only read (by both kernels), so one table serves every plan with these coefficients
    p = PlannerParams(w_max=coeffs[0], w_min=coeffs[1], c1_start=coeffs[2], c1_end=coeffs[3],
                      c2_start=coeffs[4], c2_end=coeffs[5])
    w, c1, c2 = ipso_schedule(np.arange(n_iter), float(max(n_iter - 1, 1)), p)
    return np.ascontiguousarray(np.column_stack([w, c1, c2]).reshape(n_iter, 3))


@functools.lru_cache(maxsize=32)
def _constant_table(n_iter: int, w: float, c1: float, c2: float) -> FloatArray:
    return np.tile(np.array([[w, c1, c2]]), (n_iter, 1))


def _rewind(rng: np.random.Generator, state: dict[str, Any], used: int) -> None:
    """Put ``rng`` where it is after drawing ``used`` doubles from ``state``."""
    bg = rng.bit_generator
    bg.state = state
    if type(bg).__name__ in ("PCG64", "PCG64DXSM"):
        bg.advance(used)  # type: ignore[attr-defined]  # PCG64's own method: one step a double
    else:
        rng.random(used)


def optimise_problem(
    prob: Any,
    rng: np.random.Generator,
    params: PlannerParams,
    *,
    adaptive: bool = True,
    constants: PSOConstants = CLERC,
    n_particles: int | None = None,
    n_iterations: int | None = None,
    early_stop: bool = True,
    kernel: str = "auto",
    stop_cost: float | None = None,
) -> OptimiseResult:
    """``optimise(prob.cost, prob.lower, prob.upper, rng, params, ...)`` on a kernel.

    Parameters
    ----------
    prob : LaneChangeProblem
        The problem of one decision instant.
    rng : numpy.random.Generator
        Consumed exactly as :func:`~afep_sumo.core.ipso.optimise` consumes it.
    params : PlannerParams
        Eq. 19 schedule, ``v_clamp_frac``, ``penalty_scale``, ``early_stop_*``,
        ``n_particles``, ``n_iterations``.
    adaptive, constants, n_particles, n_iterations, early_stop
        As in :func:`~afep_sumo.core.ipso.optimise`.
    kernel : {"auto", "numba", "numpy"}
        See the module docstring.
    stop_cost : float, optional
        Also stop (status ``"target"``) after the first evaluation in which a feasible point
        with ``J <= stop_cost`` was found (the optimiser benchmark's time to target).

    Returns
    -------
    OptimiseResult
        As ``optimise`` returns it.
    """
    t_start = time.perf_counter()
    n = params.n_particles if n_particles is None else n_particles
    n_iter = params.n_iterations if n_iterations is None else n_iterations
    check_swarm_arguments(n, n_iter, rng)
    n, n_iter = int(n), int(n_iter)
    use = resolve_kernel(kernel)
    packed = None
    if use == "numba":
        try:
            packed = pack_problem(prob)
        except KernelUnsupported as exc:
            _warn_unsupported(exc)
            use = "numpy"
    lo = np.ascontiguousarray(prob.lower, dtype=float)
    hi = np.ascontiguousarray(prob.upper, dtype=float)
    d = lo.size
    vmax = params.v_clamp_frac * (hi - lo)
    sched = _schedule(params, n_iter, adaptive, constants)
    patience = int(params.early_stop_patience) if early_stop else 0
    tol = float(params.early_stop_tol)
    scale = float(params.penalty_scale)
    stop = -math.inf if stop_cost is None else float(stop_cost)
    state = rng.bit_generator.state
    U = rng.random(2 * n * d * (n_iter + 1))
    if packed is not None:
        comp = _compiled()
        assert comp is not None
        out = _run_compiled(comp, packed, vmax, U, sched, n, n_iter, patience, tol, scale, stop)
    else:
        out = _ipso_numpy(prob.cost, lo, hi, vmax, U, sched, n, n_iter, patience, tol, scale,
                          stop)
    x, cost, feasible, constraints, it, history, status = out
    it = int(it)
    used = 2 * n * d * (it + 1)
    if used < U.size:
        _rewind(rng, dict(state), used)
    return OptimiseResult(
        x=np.asarray(x), cost=float(cost), feasible=bool(feasible),
        constraints=np.asarray(constraints), iterations=it, evaluations=n * (it + 1),
        history=np.asarray(history), status=_STATUS[int(status)],
        elapsed_s=time.perf_counter() - t_start)


def compiled_cost(prob: Any, kernel: str = "auto") -> Any:
    """The swarm cost of ``prob`` on a kernel: ``f(X) -> (J, G)`` like ``prob.cost`` (fresh
    arrays; ``X`` of shape (K, 3), or (K, 2) with ``r = 0``); NaN comes back as +inf, as the
    optimiser reads it. With the numpy kernel (or a problem the kernel cannot read) it is
    ``prob.cost`` itself."""
    use = resolve_kernel(kernel)
    if use == "numba":
        try:
            pp = pack_problem(prob)
        except KernelUnsupported as exc:
            _warn_unsupported(exc)
        else:
            comp = _compiled()
            assert comp is not None
            fn = comp.cost

            def cost(X: FloatArray) -> tuple[FloatArray, FloatArray]:
                X = np.asarray(X, dtype=float)
                if X.ndim != 2 or X.shape[1] not in (2, 3):
                    raise ValueError(f"X must have shape (K, 2) or (K, 3), got {X.shape}")
                if X.shape[1] == 2:
                    X = np.column_stack([X, np.zeros(X.shape[0])])
                try:
                    return fn(np.ascontiguousarray(X), pp.coef, pp.cols, pp.gmat, pp.ktab,
                              pp.rows, pp.fpar)
                except SystemError as exc:
                    _raise_interrupt(exc)
                    raise

            return cost
    return prob.cost
