"""The one place the MPCs call a QP solver: DAQP (dual active set) or OSQP (ADMM), by ``solver``.

Why two: OSQP was the project's first solver and stays supported; DAQP solves the MPC's small,
dense QPs (22 moves and slacks, 109 rows) exactly in a few microseconds of C, and warm-starts from
the last active set, which in closed loop rarely changes between periods
(``benchmarks/mpc_step_time.py`` measures both in one run). Both solve

    min 1/2 x'P x + q'x   s.t.   l <= A x <= u

on a pattern fixed at setup (``P`` upper triangle, CSC); a step updates values only. The answer is
usable when its status is :data:`SOLVED` and x is finite; anything else is the caller's fallback.
Statuses keep OSQP's words where the two solvers mean the same (an iteration or time limit), so a
log reads the same whichever solved.

DAQP: the matrices dense (small problems), the bounds' infinities passed as they are; an update
that DAQP refuses (a lower bound above an upper one) is a failed step, not a stale answer; after a
failure the next solve starts from an empty active set. The tolerances ``eps_abs``/``eps_rel`` are
OSQP's (DAQP's solution is exact up to its own primal tolerance, 1e-6 of a scaled move).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from fswmpc.recipe.controllers import QP_SOLVERS as SOLVERS

#: the status of a usable answer, whichever solver
SOLVED = "solved"

#: DAQP's exit flags in words (OSQP's where the meaning is the same)
_DAQP_STATUS = {
    1: SOLVED,
    2: SOLVED,  # optimal with soft constraints (none are declared here)
    -1: "primal infeasible",
    -2: "daqp cycling",
    -3: "dual infeasible",
    -4: "maximum iterations reached",
    -5: "problem non convex",
    -6: "daqp overdetermined initial active set",
    -7: "run time limit reached",
}


@dataclass(frozen=True)
class SolverSettings:
    """How a QP is solved. ``time_limit_s`` None: no wall-time limit (a simulation).
    ``rho_interval``: OSQP's adaptive-rho interval in iterations (0: OSQP's own, timing-based)."""

    name: str = SOLVERS[0]
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 400
    time_limit_s: float | None = None
    rho_interval: int = 0

    def __post_init__(self) -> None:
        if self.name not in SOLVERS:
            raise ValueError(f"unknown QP solver {self.name!r}; allowed: {', '.join(SOLVERS)}")


@dataclass(frozen=True)
class QPAnswer:
    """One solve: x (None: unusable), the solver's iterations and status, and its own time [ms]: the
    wall time inside the solver library's calls (its updates since the last solve, and the solve)."""

    x: np.ndarray | None
    iterations: int
    status: str
    solver_ms: float = float("nan")


class QPSolver:
    """A QP set up once; :meth:`update` changes values on the setup's patterns, :meth:`solve` answers."""

    def update(
        self,
        *,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
        P_data: np.ndarray | None = None,
        A_data: np.ndarray | None = None,
    ) -> None:
        """New values: vectors whole, ``P_data``/``A_data`` in the CSC order of the setup's P and A."""
        raise NotImplementedError

    def update_dense(self, H: np.ndarray, A: np.ndarray) -> None:
        """New matrix values given dense (``H`` symmetric, ``A`` zero off the setup's pattern)."""
        self.update(P_data=H[self._P_idx], A_data=A[self._A_idx])

    def solve(self, x0: np.ndarray | None = None) -> QPAnswer:
        """Solve; ``x0``: a primal start (OSQP uses it; DAQP starts from its last active set)."""
        raise NotImplementedError


def qp_solver(
    P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray, settings: SolverSettings
) -> QPSolver:
    """The solver ``settings.name`` set up on this QP (``P``: upper triangle)."""
    cls = _DAQP if settings.name == "daqp" else _OSQP
    return cls(
        sp.csc_matrix(P), np.asarray(q, float), sp.csc_matrix(A), np.asarray(l, float), np.asarray(u, float), settings
    )


class _OSQP(QPSolver):
    def __init__(self, P, q, A, l, u, settings: SolverSettings):
        self._P_idx, self._A_idx = _csc_entries(P), _csc_entries(A)
        self.solver = osqp.OSQP()
        extra = {"adaptive_rho_interval": settings.rho_interval} if settings.rho_interval else {}
        self.solver.setup(
            P,
            q,
            A,
            l,
            u,
            verbose=False,
            eps_abs=settings.eps_abs,
            eps_rel=settings.eps_rel,
            max_iter=settings.max_iter,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            check_termination=5,
            time_limit=1e10 if settings.time_limit_s is None else settings.time_limit_s,  # OSQP default: none
            **extra,
        )
        self._lib_s = 0.0  # s inside OSQP's calls since the last solve

    def update(self, *, q=None, l=None, u=None, P_data=None, A_data=None) -> None:
        kw = {k: v for k, v in (("q", q), ("l", l), ("u", u), ("Px", P_data), ("Ax", A_data)) if v is not None}
        if kw:
            t0 = time.perf_counter()
            self.solver.update(**kw)
            self._lib_s += time.perf_counter() - t0

    def solve(self, x0=None) -> QPAnswer:
        t0 = time.perf_counter()
        if x0 is not None:
            self.solver.warm_start(x=x0)
        res = self.solver.solve(raise_error=False)
        own_ms, self._lib_s = (self._lib_s + time.perf_counter() - t0) * 1e3, 0.0
        info = res.info
        status = str(info.status)
        x = res.x
        ok = status == SOLVED and x is not None and bool(np.all(np.isfinite(x)))
        return QPAnswer(np.array(x) if ok else None, int(info.iter), status, own_ms)


class _DAQP(QPSolver):
    def __init__(self, P, q, A, l, u, settings: SolverSettings):
        self.n, self.m = P.shape[0], A.shape[0]
        # (row, column) of each stored entry, in the CSC data order update's P_data / A_data come in
        self._P_idx = _csc_entries(P)
        self._A_idx = _csc_entries(A)
        self.H = np.zeros((self.n, self.n))
        self._fill_H(P.data)
        self.A = np.ascontiguousarray(A.toarray())
        self.q, self.l, self.u = q.copy(), l.copy(), u.copy()
        self.settings = {"iter_limit": settings.max_iter, "time_limit": settings.time_limit_s or 0.0}
        self.model: daqp.Model | None = None
        self._changed: dict[str, np.ndarray] = {}
        self._cold = False  # after a failure: the next solve starts from no active constraint
        self._setup()

    def _fill_H(self, data: np.ndarray) -> None:
        r, c = self._P_idx
        self.H[r, c] = data
        self.H[c, r] = data

    def _setup(self) -> None:
        model = daqp.Model()
        flag, _ = model.setup(self.H, self.q, self.A, self.u, self.l)
        model.settings = self.settings
        self.model = model if flag >= 0 else None

    def update(self, *, q=None, l=None, u=None, P_data=None, A_data=None) -> None:
        for key, new in (("f", q), ("blower", l), ("bupper", u)):
            if new is not None:
                self._changed[key] = new
        if P_data is not None:
            self._fill_H(P_data)
            self._changed["H"] = self.H
        if A_data is not None:
            self.A[self._A_idx] = A_data
            self._changed["A"] = self.A

    def update_dense(self, H: np.ndarray, A: np.ndarray) -> None:
        np.copyto(self.H, H)
        np.copyto(self.A, A)
        self._changed["H"], self._changed["A"] = self.H, self.A

    def solve(self, x0=None) -> QPAnswer:
        ch, self._changed = self._changed, {}
        for key, attr in (("f", "q"), ("blower", "l"), ("bupper", "u")):
            if key in ch:
                setattr(self, attr, np.array(ch[key], float))
        t0 = time.perf_counter()
        if self.model is None:  # the setup was refused: try again on these values
            self._setup()
            if self.model is None:
                return QPAnswer(None, 0, "primal infeasible", (time.perf_counter() - t0) * 1e3)
        elif ch or self._cold:
            if self._cold:  # everything again, from no active constraint
                ch = {"H": self.H, "f": self.q, "A": self.A, "bupper": self.u, "blower": self.l}
                ch["sense"] = np.zeros(self.m, np.int32)
            else:
                ch.update({k: getattr(self, a) for k, a in (("f", "q"), ("blower", "l"), ("bupper", "u")) if k in ch})
            if self.model.update(**ch) < 0:  # e.g. a lower bound above an upper one
                self._cold = True
                return QPAnswer(None, 0, "primal infeasible", (time.perf_counter() - t0) * 1e3)
        x, _, flag, info = self.model.solve()
        own_ms = (time.perf_counter() - t0) * 1e3
        status = _DAQP_STATUS.get(int(flag), f"daqp exit {int(flag)}")
        ok = status == SOLVED and bool(np.all(np.isfinite(x)))
        self._cold = not ok
        return QPAnswer(np.array(x) if ok else None, int(info["iterations"]), status, own_ms)


def _csc_entries(M: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of a CSC matrix's stored entries, in the order of its ``data``."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.copy(), cols


class PatternQP:
    """A QP given dense each step (H symmetric, A with zeros off ``A_mask``) on a pattern fixed when
    it is made: P's whole upper triangle, A's mask. The solver is set up at the first solve and only
    updated after (the nonlinear MPC's SQP steps: new values in every matrix and vector)."""

    def __init__(self, n: int, A_mask: np.ndarray, settings: SolverSettings):
        self.n = n
        iu, ju = np.triu_indices(n)
        order = np.lexsort((iu, ju))  # CSC: by column, then row
        self._P_idx = (iu[order], ju[order])
        rows, cols = np.nonzero(A_mask)
        order = np.lexsort((rows, cols))
        self._A_idx = (rows[order], cols[order])
        self._A_shape = A_mask.shape
        self.settings = settings
        self.solver: QPSolver | None = None

    def solve(self, H: np.ndarray, q: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray):
        """The QP at these values, warm-started at ``x0`` (OSQP) or the last active set (DAQP)."""
        if self.solver is None:
            P = sp.csc_matrix((np.ones(len(self._P_idx[0])), self._P_idx), shape=(self.n, self.n))
            Am = sp.csc_matrix((np.ones(len(self._A_idx[0])), self._A_idx), shape=self._A_shape)
            if P.nnz != len(self._P_idx[0]) or Am.nnz != len(self._A_idx[0]):
                raise AssertionError("the QP pattern lost entries")
            P.data[:], Am.data[:] = H[self._P_idx], A[self._A_idx]  # the index order above is the CSC order
            self.solver = qp_solver(P, q, Am, lo, hi, self.settings)
        else:
            self.solver.update_dense(H, A)
            self.solver.update(q=q, l=lo, u=hi)
        return self.solver.solve(x0)
