"""The one place the nonlinear MPC calls its QP solver (OSQP, as the linear MPC does).

Each SQP step gives a QP with the same sparsity pattern and new values in P, q, A, l and u: the
pattern is fixed when the weld starts (P's whole upper triangle, the force rows dense over the
moves), so OSQP is set up once and each step only updates values (one refactorisation of its KKT
matrix, small for ~20 variables) and solves warm-started. Another solver goes here only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

#: OSQP's status of a usable answer
SOLVED = "solved"


@dataclass(frozen=True)
class QPAnswer:
    x: np.ndarray | None  # None: unusable (not solved, or not finite)
    iterations: int
    status: str


class PatternQP:
    """min 1/2 x'Px + q'x, l <= A x <= u on a fixed pattern: P dense (upper triangle), A given by a mask."""

    def __init__(self, n: int, A_mask: np.ndarray, settings: dict):
        self.n = n
        iu, ju = np.triu_indices(n)
        order = np.lexsort((iu, ju))  # CSC: by column, then row
        self._P_idx = (iu[order], ju[order])
        P = sp.csc_matrix((np.ones(len(order)), (iu[order], ju[order])), shape=(n, n))
        rows, cols = np.nonzero(A_mask)
        order = np.lexsort((rows, cols))
        self._A_idx = (rows[order], cols[order])
        A = sp.csc_matrix((np.ones(len(order)), self._A_idx), shape=A_mask.shape)
        if P.nnz != len(self._P_idx[0]) or A.nnz != len(self._A_idx[0]):
            raise AssertionError("the QP pattern lost entries")
        self._P, self._A = P, A
        self.m = A_mask.shape[0]
        self.settings = settings
        self.solver: osqp.OSQP | None = None

    def solve(self, H: np.ndarray, q: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray):
        """The QP at these values (H symmetric, A dense with zeros off the pattern), warm-started at ``x0``."""
        Px = H[self._P_idx]
        Ax = A[self._A_idx]
        if self.solver is None:
            self._P.data[:] = Px
            self._A.data[:] = Ax
            self.solver = osqp.OSQP()
            self.solver.setup(self._P, q, self._A, lo, hi, verbose=False, **self.settings)
        else:
            self.solver.update(Px=Px, Ax=Ax, q=q, l=lo, u=hi)
        self.solver.warm_start(x=x0)
        res = self.solver.solve(raise_error=False)
        status = str(res.info.status)
        x = res.x
        ok = status == SOLVED and x is not None and np.all(np.isfinite(x))
        return QPAnswer(np.array(x) if ok else None, int(res.info.iter), status)
