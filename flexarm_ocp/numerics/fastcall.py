"""Low-overhead numeric evaluation of CasADi Functions from Python.

Calling a ``casadi.Function`` with numpy arrays converts every argument to a ``DM`` and every
result back, which costs tens of microseconds — more than evaluating a whole finite-element
model.  :class:`FastFunction` binds preallocated numpy buffers to the function's memory once
(``Function.buffer``) and then only copies numbers in and out.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import ModelInputError
from ..core.validation import not_allowed


class FastFunction:
    """Numeric wrapper of a ``casadi.Function`` with dense inputs.

    Parameters
    ----------
    function : casadi.Function
        Function to wrap.  Inputs are taken as flat arrays of their nonzeros (dense inputs:
        all entries, column-major); outputs are returned as dense numpy arrays.

    Examples
    --------
    >>> f = FastFunction(model.forward_dynamics)        # doctest: +SKIP
    >>> xdot = f(x, tau)                                 # doctest: +SKIP
    """

    def __init__(self, function):
        self.function = function
        self._buffer, self._eval = function.buffer()
        self._inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, a in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(a))
        self._shapes = []
        for i in range(function.n_out()):
            sp = function.sparsity_out(i)
            if sp.is_dense():
                self._shapes.append((sp.size1(), sp.size2(), None))
            else:
                rows, cols = sp.get_triplet()
                self._shapes.append((sp.size1(), sp.size2(), (np.array(rows, dtype=int),
                                                              np.array(cols, dtype=int))))

    def _output(self, k):
        n1, n2, trip = self._shapes[k]
        buf = self._outputs[k]
        if trip is None:
            if n2 == 1:
                return buf.copy()
            return buf.reshape((n2, n1)).T.copy()  # CasADi stores column-major
        out = np.zeros((n1, n2))
        out[trip[0], trip[1]] = buf
        return out[:, 0] if n2 == 1 else out

    def __call__(self, *args):
        """Evaluate; returns one array, or a tuple when the function has several outputs.

        Parameters
        ----------
        *args : array_like
            One value per input of the function, each with that input's number of nonzeros.

        Returns
        -------
        ndarray or tuple of ndarray

        Raises
        ------
        ModelInputError
            If an argument is missing, not numeric or of the wrong size.
        """
        if len(args) != len(self._inputs):
            raise ModelInputError(f"{self.function.name()} takes {len(self._inputs)} "
                                  f"arguments, got {len(args)}")
        for i, (a, v) in enumerate(zip(self._inputs, args)):
            try:
                a[:] = np.ravel(v, order="F")  # column-major, as CasADi
            except (TypeError, ValueError):
                name = f"{self.function.name()}: {self.function.name_in(i)}"
                try:
                    count = np.asarray(v, dtype=float).size
                except (TypeError, ValueError):
                    raise not_allowed(name, v, f"must be {a.size} numbers") from None
                raise ModelInputError(f"{name} has {count} values; needs {a.size}") from None
        self._eval()
        if len(self._outputs) == 1:
            return self._output(0)
        return tuple(self._output(k) for k in range(len(self._outputs)))
