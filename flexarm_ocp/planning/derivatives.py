"""Exact derivatives of the collocation NLP (Hessian of the Lagrangian, constraint Jacobian,
objective gradient), assembled interval by interval.

The NLP of :class:`~flexarm_ocp.planning.collocation.Transcription` is a sum over intervals: the
cost and the collocation and dynamics rows of interval k depend only on its own variables
z_k = (X_k, X^c_k, A_k, U_k, T), and the continuity rows are linear.  So

    ∇²_w (σ J + λᵀ g) = Σ_k P_kᵀ ∇²_z (σ J_k + λ_kᵀ g_k) P_k,

with P_k the selection of z_k in w.  Letting CasADi differentiate the whole MX graph instead
colours the global Hessian and evaluates the interval function's second derivatives once per
colour, which on these problems dominated the solve (0.2 s per Hessian for the two-link arm, 4
elements, N = 100).  Here the interval's Hessian is one SX function, generated once, mapped
over the N intervals, and its nonzeros are scattered into the global upper triangle by one
sparse matrix product.  An optional terminal term (:mod:`.terminal`: a cost and constraint
rows on the final state and a few extra variables) adds one more small block, differentiated
the same way.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp


def interval_indices(layout, k):
    """Global indices of interval k's variables, in the order of the interval function's inputs
    (X0, vec(Xc), vec(Ac), U, T).

    Parameters
    ----------
    layout : Layout
        Positions of the variables in the decision vector.
    k : int
        Interval index, 0 ≤ k < N.

    Returns
    -------
    ndarray of int (nxs (d + 1) + nq d + nu + 1,)
        Indices into the decision vector w.
    """
    parts = [layout.X[k], layout.Xc[k], layout.A[k], layout.U[k], layout.T]
    return np.concatenate([np.arange(s.start, s.stop) for s in parts])


def _interval_symbols(interval):
    """Symbolic variables of the interval function stacked as z (its first five inputs), its
    outputs on them, and its last input: the interval's share of T, a constant of the mesh
    that the derivatives take as a parameter."""
    ins = interval.sx_in()
    return ca.vertcat(*[ca.vec(v) for v in ins[:5]]), interval.call(ins), ins[5]


def _nlp_inputs(layout, N, n):
    """MX inputs (x, p) of an nlpsol derivative function and the (len z, N) matrix of every
    interval's variables taken from x."""
    x = ca.MX.sym("x", n)
    Z = ca.horzcat(*[x[interval_indices(layout, k).tolist()] for k in range(N)])
    return x, ca.MX.sym("p", 0, 1), Z


def _row(fractions):
    """The mesh as the (1, N) constant row a mapped interval function takes."""
    return ca.DM(np.asarray(fractions, dtype=float)).T


def _to_casadi(m):
    """A scipy CSC matrix as a CasADi DM with the same sparsity."""
    m = sp.csc_matrix(m)
    return ca.DM(ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist()),
                 m.data)


def _terminal_local(terminal, what):
    """The terminal term's local derivative as an SX function of (z_t, multipliers), with the
    triplets of its nonzeros; ``what`` is "hessian", "jacobian" or "gradient"."""
    term, idx, row0 = terminal
    z, cost, h = term.symbols()
    if what == "hessian":
        lam_f, lam_h = ca.SX.sym("lam_f"), ca.SX.sym("lam_h", term.n_h)
        D = ca.triu(ca.hessian(lam_f * cost + ca.dot(lam_h, h), z)[0])
        args = [z, lam_f, lam_h]
    elif what == "jacobian":
        D = ca.jacobian(h, z)
        args = [z]
    else:
        D = ca.gradient(cost, z)
        args = [z]
    r, c = (np.asarray(v, dtype=np.int64) for v in D.sparsity().get_triplet())
    return ca.Function(f"terminal_{what}", args, [D.nz[:]]), r, c, idx, row0


def lagrangian_hessian(interval, layout, fractions, n, ng, terminal=None):
    """The ``hess_lag`` function of ``casadi.nlpsol``: (x, p, lam_f, lam_g) → triu ∇²L.

    Parameters
    ----------
    interval : casadi.Function
        (X0, Xc, Ac, U, T, F) → (g_col, g_dyn, X_end, cost) of one interval (SX); F is the
        interval's share of T.
    layout : Layout
        Positions of the variables in the decision vector.
    fractions : ndarray (N,)
        The mesh: every interval's share of T.
    n, ng : int
        Number of variables and of constraints.
    terminal : (Terminal, ndarray, int), optional
        A terminal term, the global indices of its inputs and its first constraint row.

    Returns
    -------
    casadi.Function
    """
    N = len(fractions)
    z, (g_col, g_dyn, _, cost), frac = _interval_symbols(interval)
    lam_f = ca.SX.sym("lam_f")
    lam_col = ca.SX.sym("lam_col", g_col.numel())
    lam_dyn = ca.SX.sym("lam_dyn", g_dyn.numel())
    L = lam_f * cost + ca.dot(lam_col, ca.vec(g_col)) + ca.dot(lam_dyn, ca.vec(g_dyn))
    H = ca.triu(ca.hessian(L, z)[0])
    Hs = H.sparsity()
    rows, cols = Hs.get_triplet()
    rows, cols = np.asarray(rows), np.asarray(cols)
    local = ca.Function("interval_hessian", [z, frac, lam_f, lam_col, lam_dyn], [H.nz[:]])
    nnz = rows.size
    # global positions of every interval's nonzeros, in the upper triangle
    R, C = [], []
    for k in range(N):
        idx = interval_indices(layout, k)
        r, c = idx[rows], idx[cols]
        R.append(np.minimum(r, c))
        C.append(np.maximum(r, c))
    if terminal is not None:
        t_fun, tr_, tc_, t_idx, t_row = _terminal_local(terminal, "hessian")
        R.append(np.minimum(t_idx[tr_], t_idx[tc_]))
        C.append(np.maximum(t_idx[tr_], t_idx[tc_]))
    R, C = np.concatenate(R), np.concatenate(C)
    glob = sp.csc_matrix((np.ones(R.size), (R, C)), shape=(n, n))
    glob.sum_duplicates()
    glob.sort_indices()
    sparsity = ca.Sparsity(n, n, glob.indptr.tolist(), glob.indices.tolist())
    # position of each (row, col) in the global nonzero vector (CSC order)
    key = np.asarray(C, dtype=np.int64) * n + np.asarray(R, dtype=np.int64)
    gcols = np.repeat(np.arange(n), np.diff(glob.indptr))
    gkey = gcols.astype(np.int64) * n + glob.indices.astype(np.int64)
    pos = np.searchsorted(gkey, key)
    S = _to_casadi(sp.csc_matrix((np.ones(pos.size), (pos, np.arange(pos.size))),
                                 shape=(gkey.size, pos.size)))
    x, p, Z = _nlp_inputs(layout, N, n)
    lf = ca.MX.sym("lam_f")
    lg = ca.MX.sym("lam_g", ng)
    nc, nd = g_col.numel(), g_dyn.numel()
    LC = ca.reshape(lg[:nc * N], nc, N)
    LD = ca.reshape(lg[nc * N:(nc + nd) * N], nd, N)
    vals = ca.vec(local.map(N)(Z, _row(fractions), ca.repmat(lf, 1, N), LC, LD))  # (nnz N,)
    if terminal is not None:
        n_h = terminal[0].n_h
        vals = ca.vertcat(vals, t_fun(x[t_idx.tolist()], lf, lg[t_row:t_row + n_h]))
    hval = ca.mtimes(S, vals)
    out = ca.MX(sparsity, hval) if nnz else ca.MX(sparsity)
    return ca.Function("nlp_hess_l", [x, p, lf, lg], [out],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def constraint_jacobian(interval, layout, fractions, n, g_function, terminal=None):
    """The ``jac_g`` function of ``casadi.nlpsol``: (x, p) → (g, ∂g/∂x), assembled per interval.

    Rows of g: every interval's collocation rows, then every interval's dynamics rows, then
    the continuity rows X_end,k − X_{k+1} (see ``Transcription._build``).  Each interval's
    rows depend on its own variables only, so the Jacobian is the mapped SX Jacobian of one
    interval scattered into place, plus −I on X_{k+1} in the continuity rows.

    Parameters
    ----------
    interval : casadi.Function
        The interval function (SX).
    layout : Layout
    fractions : ndarray (N,)
        The mesh: every interval's share of T.
    n : int
        Number of variables.
    g_function : casadi.Function
        x → g (the NLP's constraints).
    terminal : (Terminal, ndarray, int), optional
        A terminal term, the global indices of its inputs and its first constraint row
        (its rows follow the continuity rows).

    Returns
    -------
    casadi.Function
    """
    N = len(fractions)
    z, (g_col, g_dyn, x_end, _), frac = _interval_symbols(interval)
    rows_local = ca.vertcat(ca.vec(g_col), ca.vec(g_dyn), ca.vec(x_end))
    J = ca.jacobian(rows_local, z)
    r, c = (np.asarray(v) for v in J.sparsity().get_triplet())
    local = ca.Function("interval_jacobian", [z, frac], [J.nz[:]])
    nc, nd, ne = g_col.numel(), g_dyn.numel(), x_end.numel()
    ng = (nc + nd + ne) * N + (terminal[0].n_h if terminal is not None else 0)
    R, C = [], []
    for k in range(N):
        idx = interval_indices(layout, k)
        row_map = np.concatenate([k * nc + np.arange(nc), nc * N + k * nd + np.arange(nd),
                                  (nc + nd) * N + k * ne + np.arange(ne)])
        R.append(row_map[r])
        C.append(idx[c])
    # −I on the next boundary state in the continuity rows (constant)
    eye_r = np.concatenate([(nc + nd) * N + k * ne + np.arange(ne) for k in range(N)])
    eye_c = np.concatenate([np.arange(layout.X[k + 1].start, layout.X[k + 1].stop)
                            for k in range(N)])
    R, C = R + [eye_r], C + [eye_c]
    if terminal is not None:
        t_fun, tr_, tc_, t_idx, t_row = _terminal_local(terminal, "jacobian")
        R.append(t_row + tr_)
        C.append(t_idx[tc_])
    R, C = np.concatenate(R), np.concatenate(C)
    m = sp.csc_matrix((np.arange(1, R.size + 1, dtype=float), (R, C)), shape=(ng, n))
    m.sort_indices()
    order = m.data.astype(np.int64) - 1          # which triplet each CSC nonzero is
    sparsity = ca.Sparsity(ng, n, m.indptr.tolist(), m.indices.tolist())
    x, p, Z = _nlp_inputs(layout, N, n)
    vals = ca.vertcat(ca.vec(local.map(N)(Z, _row(fractions))), -ca.DM.ones(eye_r.size))
    if terminal is not None:
        vals = ca.vertcat(vals, t_fun(x[t_idx.tolist()]))
    jac = ca.MX(sparsity, vals[order.tolist()])
    return ca.Function("nlp_jac_g", [x, p], [g_function(x), jac], ["x", "p"],
                       ["g", "jac_g_x"])


def objective_gradient(interval, layout, fractions, n, f_function, terminal=None):
    """The ``grad_f`` function of ``casadi.nlpsol``: (x, p) → (f, ∇f), assembled per interval
    (the cost is Σ_k J_k(z_k) plus a term linear in T, whose gradient ``f_function`` gives by
    difference: ∇f = Σ_k P_kᵀ ∇J_k + ∂(f − Σ_k J_k)/∂T e_T).

    Parameters
    ----------
    interval : casadi.Function
    layout : Layout
    fractions : ndarray (N,)
        The mesh: every interval's share of T.
    n : int
        Number of variables.
    f_function : casadi.Function
        x → (f, the linear-in-T part of f) of the NLP.
    terminal : (Terminal, ndarray, int), optional
        A terminal term and the global indices of its inputs.

    Returns
    -------
    casadi.Function
    """
    N = len(fractions)
    z, outputs, frac = _interval_symbols(interval)
    local = ca.Function("interval_gradient", [z, frac], [ca.gradient(outputs[3], z)])
    idx = np.concatenate([interval_indices(layout, k) for k in range(N)])
    S = _to_casadi(sp.csc_matrix((np.ones(idx.size), (idx, np.arange(idx.size))),
                                 shape=(n, idx.size)))
    x, p, Z = _nlp_inputs(layout, N, n)
    f, dfdT = f_function(x)
    grad = ca.mtimes(S, ca.vec(local.map(N)(Z, _row(fractions))))
    if terminal is not None:
        t_fun, tr_, _, t_idx, _ = _terminal_local(terminal, "gradient")
        St = _to_casadi(sp.csc_matrix((np.ones(tr_.size), (t_idx[tr_], np.arange(tr_.size))),
                                      shape=(n, tr_.size)))
        grad = grad + ca.mtimes(St, t_fun(x[t_idx.tolist()]))
    e_T = np.zeros(n)
    e_T[layout.T.start] = 1.0
    return ca.Function("nlp_grad_f", [x, p], [f, grad + dfdT * ca.DM(e_T)], ["x", "p"],
                       ["f", "grad_f_x"])
