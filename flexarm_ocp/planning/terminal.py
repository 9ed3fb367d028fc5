"""A term of the collocation NLP at the final time: extra variables, a cost and constraint rows
that depend only on the last boundary state X_N (used by the robust planner for the residual
energies of its model instances, docs/formulation.md §F11).

The collocation NLP is otherwise a sum over intervals; keeping this term on (X_N, s) alone lets
the exact derivatives stay assembled block by block (:mod:`.derivatives`).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class Terminal:
    """Cost and constraints on the scaled final state X_N and ``n_s`` extra variables s.

    Attributes
    ----------
    function : casadi.Function
        (X_N scaled (nxs,), s (n_s,)) → (cost (1,), h (n_h,)), SX inside.
    s_lo, s_hi, s_guess : ndarray (n_s,)
        Bounds and initial value of the extra variables (as they enter ``function``).
    h_lo, h_hi : ndarray (n_h,)
        Bounds of the constraint rows h.
    """

    function: ca.Function
    s_lo: np.ndarray
    s_hi: np.ndarray
    s_guess: np.ndarray
    h_lo: np.ndarray
    h_hi: np.ndarray

    @property
    def n_s(self) -> int:
        """Number of extra variables.

        Returns
        -------
        int
        """
        return int(np.size(self.s_lo))

    @property
    def n_h(self) -> int:
        """Number of constraint rows.

        Returns
        -------
        int
        """
        return int(np.size(self.h_lo))

    def symbols(self):
        """SX inputs z = (X_N, s) stacked, and the outputs (cost, h) on them.

        Returns
        -------
        z : casadi.SX
        cost, h : casadi.SX
        """
        ins = self.function.sx_in()
        cost, h = self.function.call(ins)
        return ca.vertcat(*ins), cost, h


def terminal_indices(layout):
    """Global indices of the terminal term's inputs (X_N, then s) in the decision vector.

    Parameters
    ----------
    layout : Layout
        Positions of the variables (its ``S`` slice holds s).

    Returns
    -------
    ndarray of int
    """
    x_n, s = layout.X[-1], layout.S
    return np.concatenate([np.arange(x_n.start, x_n.stop), np.arange(s.start, s.stop)])
