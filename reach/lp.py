"""Linear programs through HiGHS (highspy), reusable for many objectives.

The reachability code solves many small LPs over the same feasible set with
different objectives (support functions in template directions). A
:class:`PolyhedronLP` builds the HiGHS model of ``{x : lo <= x <= hi, A x <= b}``
once and re-solves it per objective, warm-started, which costs tens of
microseconds per direction instead of the milliseconds of a fresh
``scipy.optimize.linprog`` call.
"""

from __future__ import annotations

import os
import sys

import highspy
import numpy as np
import scipy.sparse as sp

_INF = highspy.kHighsInf
_BANNER_SHOWN = False


def _new_highs() -> highspy.Highs:
    """A silent HiGHS instance (the first one ever made prints a banner on fd 1; swallow it)."""
    global _BANNER_SHOWN
    if not _BANNER_SHOWN:
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            solver = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
        _BANNER_SHOWN = True
    else:
        solver = highspy.Highs()
    solver.setOptionValue("output_flag", False)
    return solver


class PolyhedronLP:
    """The polyhedron ``{x : lo <= x <= hi, A x <= b}`` as a reusable HiGHS model.

    Parameters
    ----------
    A, b
        Inequality rows ``A x <= b`` (``A`` may have zero rows).
    lo, hi
        Variable bounds (``-inf``/``inf`` allowed).
    """

    def __init__(self, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        A = np.atleast_2d(np.asarray(A, dtype=float))
        n = int(np.asarray(lo).size)
        if A.size == 0:
            A = np.zeros((0, n))
        self.n = n
        self._solver = _new_highs()
        lp = highspy.HighsLp()
        lp.num_col_ = n
        lp.num_row_ = A.shape[0]
        lp.col_cost_ = np.zeros(n)
        lp.col_lower_ = np.where(np.isfinite(lo), lo, -_INF).astype(float)
        lp.col_upper_ = np.where(np.isfinite(hi), hi, _INF).astype(float)
        lp.row_lower_ = np.full(A.shape[0], -_INF)
        lp.row_upper_ = np.asarray(b, dtype=float).reshape(A.shape[0])
        mat = sp.csc_matrix(A)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = mat.indptr
        lp.a_matrix_.index_ = mat.indices
        lp.a_matrix_.value_ = mat.data
        lp.sense_ = highspy.ObjSense.kMaximize
        self._solver.passModel(lp)
        self._cols = np.arange(n, dtype=np.int32)

    def maximize(self, c: np.ndarray) -> tuple[str, float, np.ndarray | None]:
        """Maximise ``c . x``.

        Returns
        -------
        status, value, argmax
            ``status`` is ``"optimal"``, ``"infeasible"`` or ``"unbounded"``;
            ``value`` is ``+inf`` when unbounded and ``-inf`` when infeasible.
        """
        self._solver.changeColsCost(self.n, self._cols, np.asarray(c, dtype=float))
        self._solver.run()
        status = self._solver.getModelStatus()
        if status == highspy.HighsModelStatus.kOptimal:
            x = np.array(self._solver.getSolution().col_value)
            return "optimal", float(np.dot(c, x)), x
        if status == highspy.HighsModelStatus.kInfeasible:
            return "infeasible", -np.inf, None
        if status in (highspy.HighsModelStatus.kUnbounded, highspy.HighsModelStatus.kUnboundedOrInfeasible):
            # Distinguish: an unbounded-or-infeasible answer is re-checked with a zero objective.
            if status == highspy.HighsModelStatus.kUnboundedOrInfeasible and not self.feasible()[0]:
                return "infeasible", -np.inf, None
            return "unbounded", np.inf, None
        raise RuntimeError(f"HiGHS returned {status}")

    def feasible(self) -> tuple[bool, np.ndarray | None]:
        """Whether the polyhedron is non-empty, with a point of it when it is."""
        self._solver.changeColsCost(self.n, self._cols, np.zeros(self.n))
        self._solver.run()
        if self._solver.getModelStatus() == highspy.HighsModelStatus.kOptimal:
            return True, np.array(self._solver.getSolution().col_value)
        return False, None
