r"""Fixed-shape dense QP used by the CBF-MPC, with two interchangeable backends.

Every 20 ms control cycle the MPC (``control/mpc.py``) assembles one small dense QP whose
*shape* never changes for a given horizon, and whose *data* changes every cycle.  This module
solves it either through cvxpy (DPP-compiled once, solved by Clarabel) or by driving Clarabel
directly with a fixed sparsity pattern that is built once and then only updated.

Problem
-------
With decision vector :math:`z \in \mathbb{R}^{n}` (``n = shape.n_var``)

.. math::

    \min_z \quad & \lVert L z - l \rVert_2^2 + c^\top z \\
    \text{s.t.} \quad & G z \le h  && (n_\text{ineq}\ \text{rows}) \\
                      & lb_i \le z_i && i \in \mathcal{B}_\text{lb} \\
                      & z_i \le ub_i && i \in \mathcal{B}_\text{ub}

where :math:`L \in \mathbb{R}^{n_\text{ls} \times n}`, :math:`l \in \mathbb{R}^{n_\text{ls}}`,
:math:`c \in \mathbb{R}^n`, :math:`G \in \mathbb{R}^{n_\text{ineq} \times n}`,
:math:`h \in \mathbb{R}^{n_\text{ineq}}`.  Units are whatever the caller's ``z`` has (for the MPC:
stacked inputs in their SI units plus dimensionless CBF slacks); the objective is in
"cost units" and includes the constant :math:`l^\top l`.

Infinite bounds
---------------
Clarabel (with presolve off, which data updates require) cannot take infinite right-hand
sides, and the sparsity pattern must not change between cycles.  So *which* bounds exist is a
property of the **shape**, not the data: :class:`QPShape` carries ``lb_mask``/``ub_mask``
(:math:`\mathcal{B}_\text{lb}`, :math:`\mathcal{B}_\text{ub}`), fixed at construction.  Bound rows
are emitted only for masked entries.  :meth:`QPData.validate` insists that the data agree with
the mask (finite where the mask is ``True``, ``-inf``/``+inf`` where it is ``False``), so a bound
can never be silently dropped.  :meth:`QPShape.from_bounds` derives the masks from example bound
vectors.  We deliberately do *not* replace ``inf`` by a large finite number: that wrecks
Clarabel's equilibration and the interior-point centrality of the slack.

Clarabel's standard form and our mapping
----------------------------------------
Clarabel solves :math:`\min \tfrac12 z^\top P z + q^\top z` s.t. :math:`A z + s = b,\ s \in K`.
Expanding the least-squares term,

.. math::

    P = 2 L^\top L, \qquad q = -2 L^\top l + c, \qquad
    A = \begin{bmatrix} G \\ E_\text{ub} \\ -E_\text{lb} \end{bmatrix}, \qquad
    b = \begin{bmatrix}
        h \\ ub_{\mathcal{B}_\text{ub}} \\ -lb_{\mathcal{B}_\text{lb}}
    \end{bmatrix}, \qquad K = \mathbb{R}_{+}^{m},

with :math:`E_\bullet` the rows of the identity selected by the mask and
:math:`m = n_\text{ineq} + |\mathcal{B}_\text{ub}| + |\mathcal{B}_\text{lb}|`.
``P`` is passed as its upper triangle in CSC form with *every* entry stored (explicit zeros
included), ``G`` as a fully dense block, so the pattern depends on the shape alone and
``DefaultSolver.update`` can be used every cycle.  A shape may optionally declare structural
patterns for ``L`` and ``G`` (still fixed per shape); that only shrinks the stored pattern.

Clarabel update API (0.11, Python)
----------------------------------
``solver.update(P=..., q=..., A=..., b=..., settings=...)`` takes keyword arguments only.  A matrix
argument may be a scipy CSC matrix with the *identical* pattern, a full ``nzval`` vector
(length ``nnz``, in CSC order) or an ``(indices, values)`` tuple for a partial update; vectors
likewise take a full array or ``(indices, values)``.  Updates are refused when presolve is on
and (per the 0.11 sources) when structural zeros were dropped (``input_sparse_dropzeros``).  Two
surprises: (i) an unknown keyword is only *printed* ("unrecognized key"), not raised; (ii) the
new data are re-scaled with the equilibration computed at *construction*, which is never
recomputed, so if the first data set is unrepresentative call :meth:`ClarabelQP.reset`.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Literal, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

__all__ = [
    "SOLUTION_STATUSES",
    "ClarabelQP",
    "CvxpyQP",
    "QPData",
    "QPResult",
    "QPSettings",
    "QPShape",
    "QPSolver",
    "benchmark_qp",
    "make_qp_solver",
    "mpc_like_shape",
    "random_qp_data",
]

if TYPE_CHECKING:  # cvxpy is imported by the cvxpy backend only (0.5 s of start-up)
    import cvxpy as cp

Backend = Literal["clarabel", "cvxpy"]

#: Statuses for which ``QPResult.z`` is an (approximate) optimiser and may be applied.
SOLUTION_STATUSES: frozenset[str] = frozenset({"solved", "almost_solved"})

# Statuses whose last iterate is still a meaningful primal point (not a certificate), so it is
# returned as the best-effort ``z`` instead of zeros.
_ITERATE_STATUSES: frozenset[str] = SOLUTION_STATUSES | {
    "max_iter",
    "max_time",
    "insufficient_progress",
}


# --------------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------------


def _full_mask(mask: tuple[bool, ...] | None, n: int, name: str) -> tuple[bool, ...]:
    if mask is None:
        return (True,) * n
    out = tuple(bool(v) for v in mask)
    if len(out) != n:
        raise ValueError(f"{name}: expected length n_var={n}, got {len(out)}")
    return out


@dataclass(frozen=True)
class QPShape:
    """Structure of the QP, fixed for the lifetime of a solver.

    Attributes:
        n_var: number of decision variables ``n`` (>= 1).
        n_ls: number of least-squares rows, i.e. rows of ``L`` (>= 0).
        n_ineq: number of general inequality rows, i.e. rows of ``G`` (>= 0).
        lb_mask: length-``n_var`` tuple; ``True`` where ``z_i >= lb_i`` is a (finite) constraint.
            ``None`` (default) means every lower bound is finite.
        ub_mask: same for upper bounds ``z_i <= ub_i``.
        L_pattern: optional ``(n_ls, n_var)`` nested tuple of bools: structural nonzeros of
            ``L``.  ``None`` (default) = dense.  Only :class:`ClarabelQP` uses it (the pattern of
            ``P = 2 L^T L`` is derived from it); data must be exactly zero outside it.
        G_pattern: optional ``(n_ineq, n_var)`` structural nonzeros of ``G``, same rules.

    The masks are normalised to full tuples in ``__post_init__``, so two shapes compare equal
    exactly when they generate the same solver structure (usable as a cache key).

    Why the optional patterns: the dense pattern is what the MPC needs for correctness, but the
    KKT factorisation cost follows the pattern, not the values.  For an MPC-structured QP at
    H=15, nb=3 (n=75) a dense pattern measured ~10 ms per solve vs ~1.8 ms with the true
    sparsity (causal input blocks in ``G``, one slack per CBF row, diagonal slack penalty).
    """

    n_var: int
    n_ls: int
    n_ineq: int
    lb_mask: tuple[bool, ...] | None = None
    ub_mask: tuple[bool, ...] | None = None
    L_pattern: tuple[tuple[bool, ...], ...] | None = None
    G_pattern: tuple[tuple[bool, ...], ...] | None = None

    def __post_init__(self) -> None:
        for name in ("n_var", "n_ls", "n_ineq"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool):
                raise ValueError(f"{name}: expected int, got {type(v).__name__}")
            if v < 0:
                raise ValueError(f"{name}: must be >= 0, got {v}")
            object.__setattr__(self, name, int(v))
        if self.n_var < 1:
            raise ValueError("n_var: must be >= 1")
        # frozen dataclass: normalise via object.__setattr__ so equality/hash are canonical
        object.__setattr__(self, "lb_mask", _full_mask(self.lb_mask, self.n_var, "lb_mask"))
        object.__setattr__(self, "ub_mask", _full_mask(self.ub_mask, self.n_var, "ub_mask"))
        for name, rows in (("L_pattern", self.n_ls), ("G_pattern", self.n_ineq)):
            pat = getattr(self, name)
            if pat is None:
                continue
            arr = np.asarray(pat, dtype=bool)
            if arr.shape != (rows, self.n_var):
                raise ValueError(f"{name}: expected shape {(rows, self.n_var)}, got {arr.shape}")
            object.__setattr__(self, name, tuple(tuple(bool(v) for v in row) for row in arr))

    @cached_property
    def L_mask(self) -> np.ndarray:
        """``(n_ls, n_var)`` bool array of structural nonzeros of ``L`` (all ``True`` if dense)."""
        if self.L_pattern is None:
            return np.ones((self.n_ls, self.n_var), dtype=bool)
        return np.asarray(self.L_pattern, dtype=bool).reshape(self.n_ls, self.n_var)

    @cached_property
    def G_mask(self) -> np.ndarray:
        """``(n_ineq, n_var)`` bool array of structural nonzeros of ``G`` (all True if dense)."""
        if self.G_pattern is None:
            return np.ones((self.n_ineq, self.n_var), dtype=bool)
        return np.asarray(self.G_pattern, dtype=bool).reshape(self.n_ineq, self.n_var)

    @classmethod
    def from_bounds(cls, n_ls: int, n_ineq: int, lb: np.ndarray, ub: np.ndarray) -> QPShape:
        """Shape whose bound masks are ``isfinite(lb)`` / ``isfinite(ub)``; ``n_var = len(lb)``."""
        lb_a = np.asarray(lb, dtype=float).ravel()
        ub_a = np.asarray(ub, dtype=float).ravel()
        if lb_a.shape != ub_a.shape:
            raise ValueError(f"ub: shape {ub_a.shape} differs from lb shape {lb_a.shape}")
        return cls(
            n_var=lb_a.size,
            n_ls=n_ls,
            n_ineq=n_ineq,
            lb_mask=tuple(bool(v) for v in np.isfinite(lb_a)),
            ub_mask=tuple(bool(v) for v in np.isfinite(ub_a)),
        )

    @property
    def lb_index(self) -> np.ndarray:
        """Indices (int, ascending) of variables with a finite lower bound."""
        return np.flatnonzero(np.asarray(self.lb_mask, dtype=bool))

    @property
    def ub_index(self) -> np.ndarray:
        """Indices (int, ascending) of variables with a finite upper bound."""
        return np.flatnonzero(np.asarray(self.ub_mask, dtype=bool))

    @property
    def n_con(self) -> int:
        """Total inequality rows handed to the solver: ``n_ineq + #ub + #lb``."""
        assert self.lb_mask is not None and self.ub_mask is not None
        return self.n_ineq + sum(self.ub_mask) + sum(self.lb_mask)

    @cached_property
    def _fast_check(self) -> _FastCheck:
        return _FastCheck.of(self)

    def check(self, data: QPData) -> None:
        """``data.validate(self)`` for the control loop: the same acceptance, at the cost of
        a few reductions instead of ~30 array passes (~15 instead of ~80 us at H = 15).

        The structure (types, shapes, bound masks, sparsity pattern) is what a fixed-shape
        builder always gets right, so it is compared against index sets precomputed once;
        finiteness is checked every call, because a NaN from the dynamics must stop with a
        clear error. Anything the fast test does not accept, or cannot tell, goes through
        ``validate``, which names the bad field (and accepts, e.g., list inputs)."""
        if not self._fast_check.accepts(data):
            data.validate(self)


@dataclass(frozen=True, eq=False)
class _FastCheck:
    """Index sets of one shape for :meth:`QPShape.check` (built once per shape).

    Attributes:
        shapes: expected ``(L, l, c, G, h, lb, ub)`` array shapes.
        lb_on, lb_off: indices with / without a lower bound (``ub_on``, ``ub_off`` alike).
        L_off, G_off: ``float`` indicator (1 outside the declared pattern, else 0) or
            ``None`` without a pattern: ``|L| . L_off == 0`` iff ``L`` is zero outside it.
    """

    shapes: tuple[tuple[int, ...], ...]
    lb_on: np.ndarray
    lb_off: np.ndarray
    ub_on: np.ndarray
    ub_off: np.ndarray
    L_off: np.ndarray | None
    G_off: np.ndarray | None

    @staticmethod
    def of(shape: QPShape) -> _FastCheck:
        n = shape.n_var
        lb_m = np.asarray(shape.lb_mask, dtype=bool)
        ub_m = np.asarray(shape.ub_mask, dtype=bool)
        n_ls, n_ineq = shape.n_ls, shape.n_ineq
        return _FastCheck(
            shapes=((n_ls, n), (n_ls,), (n,), (n_ineq, n), (n_ineq,), (n,), (n,)),
            lb_on=np.flatnonzero(lb_m),
            lb_off=np.flatnonzero(~lb_m),
            ub_on=np.flatnonzero(ub_m),
            ub_off=np.flatnonzero(~ub_m),
            L_off=None if shape.L_pattern is None else (~shape.L_mask).astype(float),
            G_off=None if shape.G_pattern is None else (~shape.G_mask).astype(float),
        )

    def accepts(self, data: QPData) -> bool:
        """True only if ``data.validate(shape)`` would pass (never a false accept)."""
        arrays = (data.L, data.l, data.c, data.G, data.h, data.lb, data.ub)
        for arr, shp in zip(arrays, self.shapes, strict=True):
            if type(arr) is not np.ndarray or arr.dtype != np.float64 or arr.shape != shp:
                return False
        # A sum is finite iff every term is (overflow of a sum of finite values, |x| ~ 1e308,
        # only sends the data to the slow path); one reduction per array. L and G with a
        # declared pattern are tested by the pattern's dot product below instead: it reads
        # every entry, and 0 * NaN = 0 * inf = NaN, so it is 0 only if every entry is finite.
        total = 0.0
        for arr, off in zip(arrays[:5], (self.L_off, None, None, self.G_off, None), strict=True):
            if off is None:
                total += float(arr.sum())
        if not math.isfinite(total):
            return False
        for arr, on, off, inf in (
            (data.lb, self.lb_on, self.lb_off, -np.inf),
            (data.ub, self.ub_on, self.ub_off, np.inf),
        ):
            if not math.isfinite(float((arr[on] if off.size else arr).sum())):
                return False
            if off.size and not np.all(arr[off] == inf):
                return False
        for arr, off in ((data.L, self.L_off), (data.G, self.G_off)):
            if off is not None and float(np.vdot(np.abs(arr), off)) != 0.0:
                return False
        return True


@dataclass(frozen=True, eq=False)
class QPData:
    """Numerical data of one QP instance (one control cycle).

    Attributes (shapes with ``n = n_var``):
        L: ``(n_ls, n)`` least-squares matrix.
        l: ``(n_ls,)`` least-squares target.
        c: ``(n,)`` linear cost.
        G: ``(n_ineq, n)`` inequality matrix.
        h: ``(n_ineq,)`` inequality right-hand side (finite; to disable a row use a large
            finite value, the pattern must not change).
        lb: ``(n,)`` lower bounds, ``-inf`` where the shape has no lower bound.
        ub: ``(n,)`` upper bounds, ``+inf`` where the shape has no upper bound.

    ``eq=False`` because ndarray equality is elementwise; identity comparison is the only
    unambiguous one.
    """

    L: np.ndarray
    l: np.ndarray
    c: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray

    def infer_shape(self) -> QPShape:
        """Shape implied by the array sizes and the finiteness of the bounds."""
        return QPShape.from_bounds(
            n_ls=int(np.shape(self.L)[0]), n_ineq=int(np.shape(self.G)[0]), lb=self.lb, ub=self.ub
        )

    def validate(self, shape: QPShape | None = None) -> None:
        """Check shapes, dtypes and finiteness; raise ``ValueError`` naming the bad field.

        Args:
            shape: if given, sizes must match it and the bounds must agree with its masks
                (finite where the mask is ``True``, ``-inf``/``+inf`` where ``False``).
                If ``None``, only internal consistency is checked (NaN bounds rejected,
                ``lb = +inf`` / ``ub = -inf`` rejected).

        ``lb > ub`` is *not* an error here: it is a legitimate (infeasible) problem and the
        solvers report it via their status.
        """
        arrays: dict[str, np.ndarray] = {}
        for name in ("L", "l", "c", "G", "h", "lb", "ub"):
            value = getattr(self, name)
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name}: not convertible to a float array ({exc})") from exc
            arrays[name] = arr

        L, G = arrays["L"], arrays["G"]
        if L.ndim != 2:
            raise ValueError(f"L: expected 2-D (n_ls, n_var), got shape {L.shape}")
        if G.ndim != 2:
            raise ValueError(f"G: expected 2-D (n_ineq, n_var), got shape {G.shape}")
        n = shape.n_var if shape is not None else L.shape[1]
        n_ls = shape.n_ls if shape is not None else L.shape[0]
        n_ineq = shape.n_ineq if shape is not None else G.shape[0]
        expected = {
            "L": (n_ls, n),
            "l": (n_ls,),
            "c": (n,),
            "G": (n_ineq, n),
            "h": (n_ineq,),
            "lb": (n,),
            "ub": (n,),
        }
        for name, exp in expected.items():
            if arrays[name].shape != exp:
                raise ValueError(f"{name}: expected shape {exp}, got {arrays[name].shape}")
        for name in ("L", "l", "c", "G", "h"):
            if not np.all(np.isfinite(arrays[name])):
                raise ValueError(f"{name}: contains NaN or inf")
        if shape is not None:
            for name, pattern, mask_fn in (
                ("L", shape.L_pattern, lambda: shape.L_mask),
                ("G", shape.G_pattern, lambda: shape.G_mask),
            ):
                # entries outside a declared pattern would be silently dropped by ClarabelQP
                if pattern is not None and np.any(arrays[name][~mask_fn()] != 0.0):
                    raise ValueError(f"{name}: nonzero entry outside shape.{name}_pattern")

        lb, ub = arrays["lb"], arrays["ub"]
        for name, arr, bad_inf in (("lb", lb, np.inf), ("ub", ub, -np.inf)):
            if np.any(np.isnan(arr)):
                raise ValueError(f"{name}: contains NaN")
            if np.any(arr == bad_inf):
                raise ValueError(f"{name}: contains {bad_inf} (infeasible by construction)")
        if shape is not None:
            for name, arr, mask in (("lb", lb, shape.lb_mask), ("ub", ub, shape.ub_mask)):
                m = np.asarray(mask, dtype=bool)
                fin = np.isfinite(arr)
                if np.any(m & ~fin):
                    i = int(np.flatnonzero(m & ~fin)[0])
                    raise ValueError(
                        f"{name}: entry {i} is infinite but shape.{name}_mask marks it finite"
                    )
                if np.any(~m & fin):
                    i = int(np.flatnonzero(~m & fin)[0])
                    raise ValueError(
                        f"{name}: entry {i} is finite ({arr[i]}) but shape.{name}_mask has no "
                        "bound there; it would be silently ignored"
                    )


@dataclass(frozen=True, eq=False)
class QPResult:
    """Outcome of one solve.  Never carries NaNs in ``z``.

    Attributes:
        z: ``(n_var,)`` solution; the last iterate for ``max_iter``/``max_time``/
            ``insufficient_progress``; zeros when there is no primal point (infeasible,
            unbounded, numerical failure).
        status: one of ``"solved"``, ``"almost_solved"``, ``"infeasible"``,
            ``"almost_infeasible"``, ``"unbounded"``, ``"almost_unbounded"``, ``"max_iter"``,
            ``"max_time"``, ``"numerical_error"``, ``"insufficient_progress"``, ``"unsolved"``.
            (cvxpy reports Clarabel's iteration and time limits both as ``"max_iter"``.)
        solve_ms: wall time [ms] (see the backend classes for what is included).
        iterations: interior-point iterations (0 if unknown).
        backend: ``"clarabel"`` or ``"cvxpy"``.
        data: the instance, when ``z`` is a primal point of it (else ``None``), for
            :attr:`objective`.
    """

    z: np.ndarray
    status: str
    solve_ms: float
    iterations: int
    backend: str
    data: QPData | None = field(default=None, repr=False)

    @cached_property
    def objective(self) -> float:
        """``||L z - l||^2 + c^T z`` at ``z`` [cost units], ``inf`` when there is no primal
        point; evaluated on first read (the control loop never reads it)."""
        d = self.data
        if d is None:
            return math.inf
        return _objective(np.asarray(d.L, float), np.asarray(d.l, float), np.asarray(d.c, float), self.z)

    @property
    def ok(self) -> bool:
        """``True`` if ``status`` is ``"solved"`` or ``"almost_solved"``."""
        return self.status in SOLUTION_STATUSES


@dataclass(frozen=True)
class QPSettings:
    """Interior-point settings shared by both backends so their answers are comparable.

    Tolerances are Clarabel's (dimensionless, relative/absolute on the scaled problem).
    ``time_limit_s`` is a hard wall-clock cap per solve [s]; ``inf`` means none.
    ``direct_solve_method="qdldl"``: for these small dense KKT systems it measured faster than
    ``"faer"`` (which ``"auto"`` picks), e.g. 120 vs 300+ ms at n=120, m=540.
    ``iterative_refinement=False``: Clarabel refines every KKT solve (two per iteration) by
    default; on the MPC's QPs (H = 1-15, 0-3 obstacles, ~3700 cycles of scenarios A-D) that
    cost 20-30 % of the solve and changed neither the iteration counts (mean 7-14.5, the
    same +-0.1) nor the accuracy (every instance solved; no farther from a 1e-10 solution
    than with refinement; paper-a H = 15: plans within 2e-5 of the refined ones).
    Termination is tested on the true residuals either way, so the tolerances still hold;
    set it to ``True`` for ill-conditioned problems.
    """

    tol_gap_abs: float = 1e-8
    tol_gap_rel: float = 1e-8
    tol_feas: float = 1e-8
    tol_infeas_abs: float = 1e-8
    tol_infeas_rel: float = 1e-8
    max_iter: int = 100
    time_limit_s: float = math.inf
    direct_solve_method: str = "qdldl"
    iterative_refinement: bool = False
    extra: dict[str, object] = field(default_factory=dict)

    def clarabel_options(self) -> dict[str, object]:
        """Clarabel ``DefaultSettings`` attribute values (also usable as cvxpy solver kwargs)."""
        opts: dict[str, object] = {
            "verbose": False,
            # data updates are refused with presolve on; and presolve would change the row
            # set (it strips |b| > 1e20 rows), breaking the fixed pattern
            "presolve_enable": False,
            "chordal_decomposition_enable": False,
            "input_sparse_dropzeros": False,
            "tol_gap_abs": self.tol_gap_abs,
            "tol_gap_rel": self.tol_gap_rel,
            "tol_feas": self.tol_feas,
            "tol_infeas_abs": self.tol_infeas_abs,
            "tol_infeas_rel": self.tol_infeas_rel,
            "max_iter": int(self.max_iter),
            "time_limit": float(self.time_limit_s),
            "direct_solve_method": self.direct_solve_method,
            "iterative_refinement_enable": bool(self.iterative_refinement),
        }
        opts.update(self.extra)
        return opts

    def to_clarabel(self) -> clarabel.DefaultSettings:
        settings = clarabel.DefaultSettings()
        for key, value in self.clarabel_options().items():
            setattr(settings, key, value)
        return settings


class QPSolver(Protocol):
    """What :func:`make_qp_solver` returns."""

    shape: QPShape
    backend: str

    def solve(self, data: QPData) -> QPResult: ...


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _objective(L: np.ndarray, l: np.ndarray, c: np.ndarray, z: np.ndarray) -> float:
    r = L @ z - l
    return float(r @ r + c @ z)


def _finish(
    shape: QPShape,
    data: QPData,
    x: np.ndarray | None,
    status: str,
    t0: float,
    iterations: int,
    backend: str,
) -> QPResult:
    """Build a NaN-free result; ``t0`` is the ``perf_counter`` at the start of the solve."""
    solve_ms = (time.perf_counter() - t0) * 1e3
    z = np.zeros(shape.n_var)
    point_of: QPData | None = None
    if x is not None and status in _ITERATE_STATUSES:
        xa = np.asarray(x, dtype=float).ravel()
        if xa.shape == (shape.n_var,) and np.all(np.isfinite(xa)):
            z, point_of = xa, data
    return QPResult(
        z=z,
        status=status,
        solve_ms=solve_ms,
        iterations=int(iterations),
        backend=backend,
        data=point_of,
    )


# --------------------------------------------------------------------------------------------
# Backend (a): cvxpy
# --------------------------------------------------------------------------------------------

def _cvxpy_status() -> dict[str, str]:
    import cvxpy as cp

    return {
        cp.OPTIMAL: "solved",
        cp.OPTIMAL_INACCURATE: "almost_solved",
        cp.INFEASIBLE: "infeasible",
        cp.INFEASIBLE_INACCURATE: "almost_infeasible",
        cp.UNBOUNDED: "unbounded",
        cp.UNBOUNDED_INACCURATE: "almost_unbounded",
        cp.USER_LIMIT: "max_iter",
        cp.SOLVER_ERROR: "numerical_error",
    }


class CvxpyQP:
    """The QP as a DPP-compliant cvxpy problem, solved by Clarabel through cvxpy.

    The problem is built once from Parameters; cvxpy caches the DPP canonicalisation on the
    first ``solve`` and afterwards only re-evaluates the parameter-to-data map.  The cost is
    written ``sum_squares(Lp @ z - lp) + cp @ z``: a Parameter times the Variable inside an
    affine argument is DPP, whereas ``quad_form(z, Pparam)`` is not.

    ``solve_ms`` covers setting the Parameter values plus the whole ``problem.solve`` call,
    i.e. the cvxpy overhead is included on purpose.
    """

    backend: str = "cvxpy"

    def __init__(self, shape: QPShape, settings: QPSettings | None = None) -> None:
        import cvxpy as cp

        self._cp = cp
        self._status = _cvxpy_status()
        self.shape = shape
        self.settings = settings if settings is not None else QPSettings()
        n = shape.n_var
        self._z = cp.Variable(n, name="z")
        self._c = cp.Parameter(n, name="c")
        cost: cp.Expression = self._c @ self._z
        # zero-sized Parameters are avoided: cvxpy handles them poorly and they add nothing
        self._L: cp.Parameter | None = None
        self._l: cp.Parameter | None = None
        if shape.n_ls > 0:
            self._L = cp.Parameter((shape.n_ls, n), name="L")
            self._l = cp.Parameter(shape.n_ls, name="l")
            cost = cp.sum_squares(self._L @ self._z - self._l) + cost
        constraints: list[cp.Constraint] = []
        self._G: cp.Parameter | None = None
        self._h: cp.Parameter | None = None
        if shape.n_ineq > 0:
            self._G = cp.Parameter((shape.n_ineq, n), name="G")
            self._h = cp.Parameter(shape.n_ineq, name="h")
            constraints.append(self._G @ self._z <= self._h)
        self._lb_idx = shape.lb_index
        self._ub_idx = shape.ub_index
        self._lb: cp.Parameter | None = None
        self._ub: cp.Parameter | None = None
        if self._ub_idx.size:
            self._ub = cp.Parameter(self._ub_idx.size, name="ub")
            constraints.append(self._z[self._ub_idx] <= self._ub)
        if self._lb_idx.size:
            self._lb = cp.Parameter(self._lb_idx.size, name="lb")
            constraints.append(self._z[self._lb_idx] >= self._lb)
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        self._solver_opts = self.settings.clarabel_options()
        self.n_solves = 0

    def is_dpp(self) -> bool:
        return bool(self.problem.is_dpp())

    def solve(self, data: QPData) -> QPResult:
        """Solve one instance.  Raises ``ValueError`` only for malformed ``data``."""
        self.shape.check(data)
        t0 = time.perf_counter()
        self._c.value = np.asarray(data.c, dtype=float)
        if self._L is not None and self._l is not None:
            self._L.value = np.asarray(data.L, dtype=float)
            self._l.value = np.asarray(data.l, dtype=float)
        if self._G is not None and self._h is not None:
            self._G.value = np.asarray(data.G, dtype=float)
            self._h.value = np.asarray(data.h, dtype=float)
        if self._ub is not None:
            self._ub.value = np.asarray(data.ub, dtype=float)[self._ub_idx]
        if self._lb is not None:
            self._lb.value = np.asarray(data.lb, dtype=float)[self._lb_idx]
        iterations = 0
        try:
            self.problem.solve(solver=self._cp.CLARABEL, **self._solver_opts)
            status = self._status.get(str(self.problem.status), "numerical_error")
            stats = self.problem.solver_stats
            if stats is not None and stats.num_iters is not None:
                iterations = int(stats.num_iters)
        except self._cp.error.SolverError:
            # cvxpy raises when Clarabel fails hard; the contract is to report, not raise
            status = "numerical_error"
        self.n_solves += 1
        x = self._z.value if status in _ITERATE_STATUSES else None
        return _finish(self.shape, data, x, status, t0, iterations, self.backend)


# --------------------------------------------------------------------------------------------
# Backend (b): Clarabel directly, fixed dense pattern + update()
# --------------------------------------------------------------------------------------------


def _clarabel_status_map() -> dict[object, str]:
    names = {
        "Solved": "solved",
        "AlmostSolved": "almost_solved",
        "PrimalInfeasible": "infeasible",
        "AlmostPrimalInfeasible": "almost_infeasible",
        "DualInfeasible": "unbounded",
        "AlmostDualInfeasible": "almost_unbounded",
        "MaxIterations": "max_iter",
        "MaxTime": "max_time",
        "NumericalError": "numerical_error",
        "InsufficientProgress": "insufficient_progress",
        "Unsolved": "unsolved",
        "CallbackTerminated": "unsolved",
    }
    return {
        getattr(clarabel.SolverStatus, k): v
        for k, v in names.items()
        if hasattr(clarabel.SolverStatus, k)
    }


_CLARABEL_STATUS = _clarabel_status_map()


class ClarabelQP:
    """The QP handed to ``clarabel.DefaultSolver`` directly, with a shape-fixed CSC pattern.

    Pattern (decided in ``__init__`` from the shape only; dense unless the shape declares
    ``L_pattern``/``G_pattern``):

    * ``P`` (n x n): upper triangle, column-major; dense: all ``n (n + 1) / 2`` entries, stored
      even when zero.  With ``L_pattern``: the structural pattern of ``L^T L`` plus the diagonal.
    * ``A`` (m x n): per column ``j``: the rows of ``G`` (all ``n_ineq``, or those in
      ``G_pattern``), then the ``+1`` of the upper-bound row of ``z_j`` if ``ub_mask[j]``, then
      the ``-1`` of its lower-bound row if ``lb_mask[j]``.  Bound entries are constants; only
      the ``G`` slots change.

    The first :meth:`solve` constructs the solver (``n_builds`` becomes 1); later calls write the
    new ``nzval``/vectors with ``solver.update(P=, q=, A=, b=)`` and re-solve.  This reuses
    Clarabel's allocations, KKT pattern and symbolic factorisation, but also the *equilibration
    scaling of the first data set*; call :meth:`reset` to force a rebuild on the next solve.

    ``solve_ms`` covers assembling ``P, q, A, b`` + update (or construction) + solve.
    """

    backend: str = "clarabel"

    def __init__(self, shape: QPShape, settings: QPSettings | None = None) -> None:
        self.shape = shape
        self.settings = settings if settings is not None else QPSettings()
        n, n_ineq = shape.n_var, shape.n_ineq
        self._lb_idx = shape.lb_index
        self._ub_idx = shape.ub_index
        n_ub, n_lb = self._ub_idx.size, self._lb_idx.size
        self.m = n_ineq + n_ub + n_lb

        # P pattern: structural nonzeros of L^T L (columns sharing a row of L), upper triangle,
        # plus the whole diagonal so Clarabel's regularisation always has a slot.  Dense L gives
        # the full upper triangle, n (n + 1) / 2 entries.
        L_mask = shape.L_mask.astype(np.int64)
        p_mask = np.triu((L_mask.T @ L_mask) > 0) | np.eye(n, dtype=bool)
        # column-major (CSC) order of the upper-triangle entries: iterate over p_mask.T row-wise
        cols, rows = np.nonzero(p_mask.T)
        self._p_flat = rows * n + cols  # flat index into the dense (symmetric) n x n P
        self._p_indices = rows.astype(np.int64)
        self._p_indptr = np.concatenate(([0], np.cumsum(p_mask.sum(axis=0)))).astype(np.int64)

        # A pattern, column by column: pattern rows of G, then the +1 of z_j's upper-bound row
        # (if any), then the -1 of its lower-bound row (if any).  Bound entries are constants.
        G_mask = shape.G_mask
        has_ub = np.asarray(shape.ub_mask, dtype=bool)
        has_lb = np.asarray(shape.lb_mask, dtype=bool)
        ub_row = np.full(n, -1, dtype=np.int64)
        ub_row[self._ub_idx] = n_ineq + np.arange(n_ub)
        lb_row = np.full(n, -1, dtype=np.int64)
        lb_row[self._lb_idx] = n_ineq + n_ub + np.arange(n_lb)
        indices: list[np.ndarray] = []
        values: list[np.ndarray] = []
        g_flat: list[np.ndarray] = []
        g_slots: list[np.ndarray] = []
        indptr = [0]
        for j in range(n):
            g_rows = np.flatnonzero(G_mask[:, j]).astype(np.int64)
            g_flat.append(g_rows * n + j)  # flat index into G (C order)
            g_slots.append(indptr[-1] + np.arange(g_rows.size, dtype=np.int64))
            col_rows = [g_rows]
            col_vals = [np.zeros(g_rows.size)]
            if has_ub[j]:
                col_rows.append(np.array([ub_row[j]], dtype=np.int64))
                col_vals.append(np.array([1.0]))
            if has_lb[j]:
                col_rows.append(np.array([lb_row[j]], dtype=np.int64))
                col_vals.append(np.array([-1.0]))
            indices.append(np.concatenate(col_rows))
            values.append(np.concatenate(col_vals))
            indptr.append(indptr[-1] + indices[-1].size)
        self._a_indptr = np.asarray(indptr, dtype=np.int64)
        self._a_indices = np.concatenate(indices)
        self._a_data = np.concatenate(values)
        # nzval[_g_slots] = G.ravel()[_g_flat] fills every G slot in one vectorised write
        self._g_flat = np.concatenate(g_flat)
        self._g_slots = np.concatenate(g_slots)
        self._b = np.zeros(self.m)
        self._cones = [clarabel.NonnegativeConeT(self.m)] if self.m > 0 else []

        self._solver: clarabel.DefaultSolver | None = None
        self.n_builds = 0
        self.n_updates = 0
        self.n_solves = 0

    @property
    def nnz_P(self) -> int:
        return int(self._p_indices.size)

    @property
    def nnz_A(self) -> int:
        return int(self._a_indices.size)

    @property
    def solver(self) -> clarabel.DefaultSolver | None:
        """The underlying persistent Clarabel solver (``None`` before the first solve)."""
        return self._solver

    def reset(self) -> None:
        """Drop the Clarabel solver; the next :meth:`solve` rebuilds it (fresh equilibration)."""
        self._solver = None

    def assemble(self, data: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(P_nzval, q, A_nzval, b)`` in the fixed pattern (no validation).

        Shapes: ``P_nzval`` ``(nnz_P,)`` (``n(n+1)/2`` if dense), ``q`` ``(n,)``,
        ``A_nzval`` ``(nnz_A,)``, ``b`` ``(m,)``.
        """
        L = np.asarray(data.L, dtype=float)
        l = np.asarray(data.l, dtype=float)
        c = np.asarray(data.c, dtype=float)
        G = np.asarray(data.G, dtype=float)
        p_full = 2.0 * (L.T @ L)
        p_nz = p_full.ravel()[self._p_flat]
        q = c - 2.0 * (L.T @ l)
        a_nz = self._a_data.copy()
        a_nz[self._g_slots] = G.ravel()[self._g_flat]
        b = self._b
        n_ineq, n_ub = self.shape.n_ineq, self._ub_idx.size
        b[:n_ineq] = np.asarray(data.h, dtype=float)
        b[n_ineq : n_ineq + n_ub] = np.asarray(data.ub, dtype=float)[self._ub_idx]
        b[n_ineq + n_ub :] = -np.asarray(data.lb, dtype=float)[self._lb_idx]
        return p_nz, q, a_nz, b.copy()

    def _build(self, p_nz: np.ndarray, q: np.ndarray, a_nz: np.ndarray, b: np.ndarray) -> None:
        n = self.shape.n_var
        # csc_array built from (data, indices, indptr) keeps explicit zeros; clarabel reads the
        # .data/.indices/.indptr attributes as they are (input_sparse_dropzeros=False)
        P = sp.csc_array((p_nz, self._p_indices, self._p_indptr), shape=(n, n))
        A = sp.csc_array((a_nz, self._a_indices, self._a_indptr), shape=(self.m, n))
        self._solver = clarabel.DefaultSolver(P, q, A, b, self._cones, self.settings.to_clarabel())
        self.n_builds += 1
        if not self._solver.is_data_update_allowed():  # pragma: no cover - settings forbid it
            raise RuntimeError("clarabel refuses data updates; check presolve/dropzeros settings")

    def solve(self, data: QPData) -> QPResult:
        """Solve one instance.  Raises ``ValueError`` only for malformed ``data``."""
        self.shape.check(data)
        t0 = time.perf_counter()
        p_nz, q, a_nz, b = self.assemble(data)
        try:
            if self._solver is None:
                self._build(p_nz, q, a_nz, b)
            else:
                try:
                    # lists convert to Rust Vec<f64> about 2x faster than ndarrays (measured)
                    self._solver.update(
                        P=p_nz.tolist(), q=q.tolist(), A=a_nz.tolist(), b=b.tolist()
                    )
                    self.n_updates += 1
                except Exception:
                    # cannot happen with a fixed pattern, but a rebuild beats failing the cycle
                    self._build(p_nz, q, a_nz, b)
            assert self._solver is not None
            sol = self._solver.solve()
        except Exception:
            self._solver = None  # do not reuse a solver in an unknown state
            return _finish(self.shape, data, None, "numerical_error", t0, 0, self.backend)
        self.n_solves += 1
        status = _CLARABEL_STATUS.get(sol.status, "numerical_error")
        x = np.asarray(sol.x, dtype=float) if status in _ITERATE_STATUSES else None
        return _finish(self.shape, data, x, status, t0, int(sol.iterations), self.backend)


# --------------------------------------------------------------------------------------------
# Factory, random instances, benchmark
# --------------------------------------------------------------------------------------------


def make_qp_solver(
    backend: Backend, shape: QPShape, settings: QPSettings | None = None
) -> ClarabelQP | CvxpyQP:
    """Return a solver for ``shape``: ``"clarabel"`` -> :class:`ClarabelQP`, ``"cvxpy"`` ->
    :class:`CvxpyQP`.  Raises ``ValueError`` for an unknown backend."""
    if backend == "clarabel":
        return ClarabelQP(shape, settings)
    if backend == "cvxpy":
        return CvxpyQP(shape, settings)
    raise ValueError(f"backend: expected 'clarabel' or 'cvxpy', got {backend!r}")


def random_qp_data(shape: QPShape, rng: np.random.Generator) -> QPData:
    """Random instance of ``shape`` that is feasible by construction.

    A point ``z0 ~ N(0, 1)`` is drawn, ``h = G z0 + U(0.1, 1)`` and the finite bounds are
    ``z0 -/+ U(0.5, 1.5)``.  ``l`` is drawn so that the unconstrained optimum lies outside the
    feasible set often enough to make some constraints active.  Bounded below if every variable
    is boxed or ``L`` has full column rank (``n_ls >= n_var``, almost surely).
    """
    n, n_ls, n_ineq = shape.n_var, shape.n_ls, shape.n_ineq
    z0 = rng.standard_normal(n)
    L = rng.standard_normal((n_ls, n)) * shape.L_mask  # respect a declared sparsity pattern
    l = L @ (z0 + 2.0 * rng.standard_normal(n)) + 0.1 * rng.standard_normal(n_ls)
    c = 0.1 * rng.standard_normal(n)
    G = rng.standard_normal((n_ineq, n)) * shape.G_mask
    h = G @ z0 + rng.uniform(0.1, 1.0, n_ineq)
    lb = np.where(np.asarray(shape.lb_mask, bool), z0 - rng.uniform(0.5, 1.5, n), -np.inf)
    ub = np.where(np.asarray(shape.ub_mask, bool), z0 + rng.uniform(0.5, 1.5, n), np.inf)
    return QPData(L=L, l=l, c=c, G=G, h=h, lb=lb, ub=ub)


def mpc_like_shape(
    horizon: int, n_barriers: int, n_ineq: int | None = None, structured: bool = False
) -> QPShape:
    """Shape resembling the CBF-MPC: ``z = [u (2H, boxed); slacks (nb*H, >= 0)]``.

    ``n_ls = n_var`` (tracking + slack penalty rows); ``n_ineq`` defaults to ``nb*H`` (one CBF
    row per barrier and step).  ``structured=True`` declares the MPC's sparsity: tracking rows
    dense over the inputs only, one penalty row per slack, and CBF row ``(k, b)`` touching the
    inputs of steps ``0..k`` plus its own slack (requires the default ``n_ineq``).
    """
    n_u, n_s = 2 * horizon, n_barriers * horizon
    n = n_u + n_s
    L_pattern = G_pattern = None
    if structured:
        if n_ineq is not None and n_ineq != n_s:
            raise ValueError("n_ineq: structured shapes use one CBF row per barrier and step")
        Lm = np.zeros((n, n), dtype=bool)
        Lm[:n_u, :n_u] = True
        Lm[np.arange(n_u, n), np.arange(n_u, n)] = True
        Gm = np.zeros((n_s, n), dtype=bool)
        for k in range(horizon):
            for b in range(n_barriers):
                r = k * n_barriers + b
                Gm[r, : 2 * (k + 1)] = True
                Gm[r, n_u + r] = True
        L_pattern = tuple(map(tuple, Lm.tolist()))
        G_pattern = tuple(map(tuple, Gm.tolist()))
    return QPShape(
        n_var=n,
        n_ls=n,
        n_ineq=n_s if n_ineq is None else n_ineq,
        lb_mask=(True,) * n,
        ub_mask=(True,) * n_u + (False,) * n_s,
        L_pattern=L_pattern,
        G_pattern=G_pattern,
    )


def benchmark_qp(
    shape: QPShape,
    repeats: int = 50,
    seed: int = 0,
    settings: QPSettings | None = None,
) -> dict[str, float]:
    """Median wall time per solve [ms] of both backends on ``repeats`` random instances.

    Each backend is built once; its first (building) solve is reported separately as
    ``*_first_ms`` and excluded from the median, as in the control loop.  Instances are
    generated before timing.  Also reports the largest ``|z_clarabel - z_cvxpy|`` over the
    instances that both solved, as a sanity check; with the default 1e-8 tolerances it mostly
    measures the conditioning of the random ``L`` (square Gaussian, cond up to ~1e3), not a
    disagreement of the formulations.
    """
    rng = np.random.default_rng(seed)
    instances = [random_qp_data(shape, rng) for _ in range(repeats + 1)]
    out: dict[str, float] = {
        "n_var": float(shape.n_var),
        "n_ls": float(shape.n_ls),
        "n_ineq": float(shape.n_ineq),
        "n_con": float(shape.n_con),
        "repeats": float(repeats),
    }
    zs: dict[str, list[np.ndarray | None]] = {}
    backend: Backend
    for backend in ("clarabel", "cvxpy"):
        solver = make_qp_solver(backend, shape, settings)
        first = solver.solve(instances[0])
        times: list[float] = []
        z_list: list[np.ndarray | None] = []
        for inst in instances[1:]:
            res = solver.solve(inst)
            times.append(res.solve_ms)
            z_list.append(res.z if res.ok else None)
        out[f"{backend}_first_ms"] = first.solve_ms
        out[f"{backend}_median_ms"] = statistics.median(times) if times else math.nan
        out[f"{backend}_solved_frac"] = (
            sum(z is not None for z in z_list) / len(z_list) if z_list else math.nan
        )
        zs[backend] = z_list
    diffs = [
        float(np.max(np.abs(a - b)))
        for a, b in zip(zs["clarabel"], zs["cvxpy"], strict=True)
        if a is not None and b is not None
    ]
    out["max_abs_z_diff"] = max(diffs) if diffs else math.nan
    return out


def _main() -> None:  # pragma: no cover - manual benchmark entry point
    import argparse

    parser = argparse.ArgumentParser(description="Benchmark the MPC QP backends.")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--nb", type=int, default=3, help="barriers per step")
    parser.add_argument("--horizons", type=int, nargs="+", default=[5, 15])
    parser.add_argument("--n-ineq", type=int, default=None, help="override G rows")
    parser.add_argument(
        "--structured", action="store_true", help="declare the MPC sparsity pattern"
    )
    args = parser.parse_args()
    for H in args.horizons:
        shape = mpc_like_shape(H, args.nb, args.n_ineq, structured=args.structured)
        r = benchmark_qp(shape, repeats=args.repeats)
        tag = "structured" if args.structured else "dense"
        print(
            f"{tag:10s} H={H:2d} n_var={shape.n_var:3d} n_ineq={shape.n_ineq:3d} "
            f"m={shape.n_con:3d}  "
            f"clarabel {r['clarabel_median_ms']:7.3f} ms (first {r['clarabel_first_ms']:.2f})  "
            f"cvxpy {r['cvxpy_median_ms']:7.3f} ms (first {r['cvxpy_first_ms']:.1f})  "
            f"max|dz| {r['max_abs_z_diff']:.1e}"
        )


if __name__ == "__main__":  # pragma: no cover
    _main()
