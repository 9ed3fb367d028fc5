"""Symbolic factorizations written out as CasADi SX graphs (no pivoting, no branches).

Straight-line code of this kind can be differentiated, mapped and compiled to C like any other
CasADi expression.  Unpivoted factorizations are used only where the matrix is dominated by a
symmetric positive definite part (a mass matrix, M/h + hK), for which they are stable.
"""
from __future__ import annotations

import casadi as ca


def cholesky_solve(M, b):
    """Solve M a = b for a symmetric positive definite SX matrix M by an unpivoted Cholesky
    factorization L Lᵀ written out symbolically (stable for SPD matrices; n³/6 operations).

    Parameters
    ----------
    M : casadi.SX
        Symmetric positive definite matrix, n × n.
    b : casadi.SX
        Right-hand side, n × 1.

    Returns
    -------
    casadi.SX
        The solution a (n × 1), as an expression of M and b.
    """
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(d)
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = (b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
    a = [None] * n
    for i in reversed(range(n)):  # Lᵀ a = y
        a[i] = (y[i] - sum((L[k][i] * a[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
    return ca.vertcat(*a)


def lu_functions(n, name):
    """SX functions (E) -> packed LU and (LU, b) -> E⁻¹ b, unpivoted Doolittle (n³/3 ops).

    Parameters
    ----------
    n : int
        Matrix size.
    name : str
        Prefix of the function names.

    Returns
    -------
    factor, solve : casadi.Function
    """
    E = ca.SX.sym("E", n, n)
    a = [[E[i, j] for j in range(n)] for i in range(n)]
    for k in range(n):
        for i in range(k + 1, n):
            a[i][k] = a[i][k] / a[k][k]
            lik = a[i][k]
            for j in range(k + 1, n):
                a[i][j] = a[i][j] - lik * a[k][j]
    LU = ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            LU[i, j] = a[i][j]
    factor = ca.Function(name + "_lu", [E], [LU])
    F, b = ca.SX.sym("LU", n, n), ca.SX.sym("b", n)
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((F[i, k] * y[k] for k in range(i)), ca.SX(0))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((F[i, k] * x[k] for k in range(i + 1, n)), ca.SX(0))) / F[i, i]
    solve = ca.Function(name + "_solve", [F, b], [ca.vertcat(*x)])
    return factor, solve


def complex_lu_functions(n, name):
    """SX functions for the complex n × n matrix Z = P + iS given as the real [[P, −S], [S, P]]:
    (P, S) -> packed LU (real and imaginary parts) and (LU_re, LU_im, b) -> [[P, −S], [S, P]]⁻¹ b
    for b = [b_re; b_im].  Half the operations of the real 2n × 2n factorization.

    Parameters
    ----------
    n : int
        Matrix size.
    name : str
        Prefix of the function names.

    Returns
    -------
    factor, solve : casadi.Function
    """
    P, S = ca.SX.sym("P", n, n), ca.SX.sym("S", n, n)
    re = [[P[i, j] for j in range(n)] for i in range(n)]
    im = [[S[i, j] for j in range(n)] for i in range(n)]
    for k in range(n):
        d = re[k][k] * re[k][k] + im[k][k] * im[k][k]
        for i in range(k + 1, n):   # l_ik = z_ik / z_kk
            a, b = re[i][k], im[i][k]
            re[i][k] = (a * re[k][k] + b * im[k][k]) / d
            im[i][k] = (b * re[k][k] - a * im[k][k]) / d
            lr, li = re[i][k], im[i][k]
            for j in range(k + 1, n):   # z_ij -= l_ik z_kj
                re[i][j] = re[i][j] - (lr * re[k][j] - li * im[k][j])
                im[i][j] = im[i][j] - (lr * im[k][j] + li * re[k][j])
    LR, LI = ca.SX(n, n), ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            LR[i, j], LI[i, j] = re[i][j], im[i][j]
    factor = ca.Function(name + "_lu", [P, S], [LR, LI])
    FR, FI, b = ca.SX.sym("LUre", n, n), ca.SX.sym("LUim", n, n), ca.SX.sym("b", 2 * n)
    yr, yi = [None] * n, [None] * n
    for i in range(n):
        yr[i], yi[i] = b[i], b[n + i]
        for k in range(i):
            yr[i] = yr[i] - (FR[i, k] * yr[k] - FI[i, k] * yi[k])
            yi[i] = yi[i] - (FR[i, k] * yi[k] + FI[i, k] * yr[k])
    xr, xi = [None] * n, [None] * n
    for i in reversed(range(n)):
        ar, ai = yr[i], yi[i]
        for k in range(i + 1, n):
            ar = ar - (FR[i, k] * xr[k] - FI[i, k] * xi[k])
            ai = ai - (FR[i, k] * xi[k] + FI[i, k] * xr[k])
        d = FR[i, i] * FR[i, i] + FI[i, i] * FI[i, i]
        xr[i] = (ar * FR[i, i] + ai * FI[i, i]) / d
        xi[i] = (ai * FR[i, i] - ar * FI[i, i]) / d
    solve = ca.Function(name + "_solve", [FR, FI, b], [ca.vertcat(*xr, *xi)])
    return factor, solve
