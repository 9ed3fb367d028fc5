"""The generated QP solver of the exported linear MPC: a dual active-set method on the
condensed QP in least-distance form, C99, static memory, bounded iterations.

With H = RᵀR (Cholesky, at export) and v = R⁻¹ u + v_u, v_u = −H⁻¹ g the unconstrained
minimiser, the condensed QP min ½ vᵀ H v + gᵀ v, lower ≤ [v; A v] ≤ upper becomes the
least-distance problem

    min ½ ‖u‖²   s.t.   l_i ≤ m_iᵀ u ≤ h_i,   m_iᵀ = a_iᵀ R⁻¹,   [l; h] = bounds − a_iᵀ v_u,

whose bounds are affine maps of ζ0 computed at export (rows with no finite bound are left
out).  The solver keeps a working set W of active rows with their sides and the Cholesky
factor of the Gram matrix M_W M_Wᵀ; u = −M_Wᵀ λ.  The factor depends on the rows only, so it
is kept between samples; adding a row appends one row to it (O(n·NV)), dropping one deletes
its row and restores the triangle by Givens rotations (O(n²)): updates instead of
refactoring, as DAQP does with its LDLᵀ factor (Arnström, Bemporad & Axehill 2022, "A dual
active-set solver for embedded quadratic programming using recursive LDLᵀ updates", IEEE
Trans. Automatic Control 67(8)).  The slacks' bounds s ≥ 0 are rows with one entry each (H is
diagonal on the slacks): active, each fixes one coordinate of u, so only the other working rows
are factored, with those coordinates left out (the Schur complement of the fixed rows' diagonal
block), and the fixed rows' multipliers follow in O(n) (docs/validation.md §V36).  From the
last sample's working set (hot start) it drops rows of negative multiplier, then repeats: add
the most violated row; while the multipliers of W are not all ≥ 0, step towards them and drop
the blocking row (the dual objective grows at every step, as in DAQP's method).  It stops at
``PFX_MAX_ITER`` changes of the working set (the caller then applies the fallback) or when no
row outside the working set is violated by more than ``PFX_PRIMAL_TOL``.  The solution is
that of the strictly convex QP, so it equals the Python controller's (DAQP) to rounding.
"""
from __future__ import annotations

__all__ = ["SOLVER_SOURCE", "MAX_ITER", "PRIMAL_TOL"]

#: working-set changes per sample before the fallback
MAX_ITER = 1000
#: violation (in the least-distance coordinates) below which a row counts as satisfied
PRIMAL_TOL = 1e-10


#: the solver (PFX_ replaced by the export's name); needs PFX_NR rows, PFX_NV variables,
#: PFX_NI dense columns, PFX_M (NR × NI), PFX_MD, PFX_TC, PFX_TV (each row's tail entry),
#: PFX_SIMPLE, PFX_MAX_ITER, PFX_PRIMAL_TOL, PFX_NSEED and PFX_SEED (the cold start's rows)
SOLVER_SOURCE = """\
/* dual active-set solver of min 1/2 |u|^2, lo <= m_r^T u <= hi.  Row r is its dense part (row
   r of PFX_M, columns 0..PFX_NI-1; PFX_MD[r] = 0 when it is zero) plus at most one entry
   PFX_TV[r] in column PFX_TC[r] >= PFX_NI (-1: none).  A simple row (PFX_SIMPLE[r]: no dense
   part, a column no other simple row has) fixes one coordinate of u when active; the working
   set is split into its simple rows S and the others G, and only G's Gram matrix with the
   fixed coordinates left out (the Schur complement of S's diagonal block) is factored,
   L L^T, with t = L^-1 (-c~), c~ the bounds of G less the fixed coordinates' share.  All of
   it is static and kept between samples (hot start). */
static int PFX_nS, PFX_nG;                  /* rows in S and in G */
/* (one entry more than a full working set: the scratch row of a dependence test) */
static int PFX_sr[PFX_NV + 1], PFX_gr[PFX_NV + 1];  /* their rows */
static double PFX_ss[PFX_NV + 1], PFX_gs[PFX_NV + 1];  /* their sides: +1 upper, -1 lower */
static double PFX_lamS[PFX_NV + 1], PFX_lamG[PFX_NV + 1];
static double PFX_lstS[PFX_NV + 1], PFX_lstG[PFX_NV + 1];
static int PFX_fix[PFX_NV];                 /* column -> entry of S fixing it, or -1 */
static char PFX_act[PFX_NR];                /* row in the working set (not searched) */
static double PFX_L[(PFX_NV + 1) * PFX_NV];  /* Cholesky factor of G's projected Gram matrix */
static double PFX_t[PFX_NV + 1], PFX_tmp[PFX_NV + 1], PFX_acc[PFX_NV + 1];
static const double *PFX_blo, *PFX_bhi;     /* this sample's bounds */

/* a.b over n entries (four partial sums) */
static double PFX_dotn(const double *a, const double *b, int n)
{
  int k;
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  for (k = 0; k + 3 < n; k += 4) {
    s0 += a[k] * b[k];
    s1 += a[k + 1] * b[k + 1];
    s2 += a[k + 2] * b[k + 2];
    s3 += a[k + 3] * b[k + 3];
  }
  for (; k < n; ++k) s0 += a[k] * b[k];
  return (s0 + s1) + (s2 + s3);
}

/* the bound c of a working row: s m_r^T u <= c */
static double PFX_bound(int r, double s)
{
  return s > 0 ? PFX_bhi[r] : -PFX_blo[r];
}

/* m_i . m_j over the free coordinates (those no row of S fixes) */
static double PFX_gram(int i, int j)
{
  double v = (PFX_MD[i] && PFX_MD[j]) ?
             PFX_dotn(PFX_M + i * PFX_NI, PFX_M + j * PFX_NI, PFX_NI) : 0.0;
  int c = PFX_TC[i];
  if (c >= 0 && c == PFX_TC[j] && PFX_fix[c] < 0) v += PFX_TV[i] * PFX_TV[j];
  return v;
}

/* the value that the row of S fixing column c gives u_c */
static double PFX_fixed(int c)
{
  int j = PFX_fix[c], r = PFX_sr[j];
  return PFX_ss[j] * PFX_bound(r, PFX_ss[j]) / PFX_TV[r];
}

/* c~ of entry i of G: its bound less the fixed coordinate's share */
static double PFX_ctil(int i)
{
  int g = PFX_gr[i], c = PFX_TC[g];
  double v = PFX_bound(g, PFX_gs[i]);
  if (c >= 0 && PFX_fix[c] >= 0) v -= PFX_gs[i] * PFX_TV[g] * PFX_fixed(c);
  return v;
}

/* entries i0.. of t (forward substitution) */
static void PFX_forward(int i0)
{
  int i;
  for (i = i0; i < PFX_nG; ++i)
    PFX_t[i] = (-PFX_ctil(i) - PFX_dotn(PFX_L + i * PFX_NV, PFX_t, i)) / PFX_L[i * PFX_NV + i];
}

/* append row r of side s to G's factor; 0 when dependent (row nG of PFX_L then holds
   L^-1 of its signed projected Gram column, for the caller) */
static int PFX_append(int r, double s)
{
  int i, n = PFX_nG;
  double d, g, *row = PFX_L + n * PFX_NV;
  for (i = 0; i < n; ++i) {
    double v = PFX_gs[i] * s * PFX_gram(PFX_gr[i], r);
    row[i] = (v - PFX_dotn(PFX_L + i * PFX_NV, row, i)) / PFX_L[i * PFX_NV + i];
  }
  g = PFX_gram(r, r);
  d = g - PFX_dotn(row, row, n);
  if (!(d > 1e-10 * g) || n + PFX_nS == PFX_NV) return 0;   /* (a full set spans u) */
  row[n] = sqrt(d);
  PFX_act[r] = 1;
  PFX_gr[n] = r;
  PFX_gs[n] = s;
  PFX_nG = n + 1;
  return 1;
}

/* refactor G from scratch (after S gained or lost a column some row of G has); 0 when
   dependent */
static int PFX_refactor(void)
{
  int i, n = PFX_nG;
  PFX_nG = 0;
  for (i = 0; i < n; ++i)
    if (!PFX_append(PFX_gr[i], PFX_gs[i])) return 0;
  PFX_forward(0);
  return 1;
}

/* does a row of G have a tail in column c? */
static int PFX_touches(int c)
{
  int i;
  for (i = 0; i < PFX_nG; ++i)
    if (PFX_TC[PFX_gr[i]] == c) return 1;
  return 0;
}

/* drop entry k of G: delete row k of the factor and restore its triangle by Givens rotations
   of columns (c, c+1), c = k..n-2, applied to t as well (O(n^2), no refactoring) */
static int PFX_drop_g(int k)
{
  int i, j, c, n = PFX_nG - 1;
  PFX_act[PFX_gr[k]] = 0;
  for (i = k; i < n; ++i) {
    PFX_gr[i] = PFX_gr[i + 1];
    PFX_gs[i] = PFX_gs[i + 1];
    PFX_lamG[i] = PFX_lamG[i + 1];
    for (j = 0; j <= i + 1; ++j) PFX_L[i * PFX_NV + j] = PFX_L[(i + 1) * PFX_NV + j];
  }
  for (c = k; c < n; ++c) {
    double a = PFX_L[c * PFX_NV + c], b = PFX_L[c * PFX_NV + c + 1];
    double r = sqrt(a * a + b * b), cs, sn, x, y;
    if (!(r > 0.0)) return 0;
    cs = a / r;
    sn = b / r;
    for (i = c; i < n; ++i) {
      x = PFX_L[i * PFX_NV + c];
      y = PFX_L[i * PFX_NV + c + 1];
      PFX_L[i * PFX_NV + c] = cs * x + sn * y;
      PFX_L[i * PFX_NV + c + 1] = cs * y - sn * x;
    }
    x = PFX_t[c];
    y = PFX_t[c + 1];
    PFX_t[c] = cs * x + sn * y;
    PFX_t[c + 1] = cs * y - sn * x;
  }
  PFX_nG = n;
  return 1;
}

/* add simple row r of side s to S (its column becomes fixed); 0 when dependent */
static int PFX_add_s(int r, double s, double lam)
{
  int c = PFX_TC[r], n = PFX_nS;
  if (PFX_fix[c] >= 0) return 0;
  PFX_sr[n] = r;
  PFX_ss[n] = s;
  PFX_lamS[n] = lam;
  PFX_fix[c] = n;
  PFX_act[r] = 1;
  PFX_nS = n + 1;
  if (PFX_touches(c)) return PFX_refactor();
  return 1;                                 /* G's Gram and c~ do not see column c */
}

/* drop entry k of S (the last entry takes its place) */
static int PFX_drop_s(int k)
{
  int c = PFX_TC[PFX_sr[k]], n = PFX_nS - 1;
  PFX_fix[c] = -1;
  PFX_act[PFX_sr[k]] = 0;
  if (k < n) {
    PFX_sr[k] = PFX_sr[n];
    PFX_ss[k] = PFX_ss[n];
    PFX_lamS[k] = PFX_lamS[n];
    PFX_lstS[k] = PFX_lstS[n];
    PFX_fix[PFX_TC[PFX_sr[k]]] = k;
  }
  PFX_nS = n;
  if (PFX_touches(c)) return PFX_refactor();
  return 1;
}

/* drop working entry k (0..nS-1: S, then G) */
static int PFX_drop(int k)
{
  return k < PFX_nS ? PFX_drop_s(k) : PFX_drop_g(k - PFX_nS);
}

/* out = L^-T b over G (column-oriented: independent updates, two columns at a time) */
static void PFX_back(const double *b, double *restrict out)
{
  int i, j, n = PFX_nG;
  for (i = 0; i < n; ++i) out[i] = b[i];
  for (j = n - 1; j >= 1; j -= 2) {
    const double *restrict lj = PFX_L + j * PFX_NV, *restrict lk = lj - PFX_NV;
    double x = out[j] / lj[j], y;
    out[j] = x;
    y = (out[j - 1] - lj[j - 1] * x) / lk[j - 1];
    out[j - 1] = y;
    for (i = 0; i < j - 1; ++i) out[i] -= lj[i] * x + lk[i] * y;
  }
  if (j == 0) out[0] /= PFX_L[0];
}

/* the multipliers of S from those of G (q: G's, out: S's; b: S's right-hand sides):
   v_r^2 q_r = b_r - s_r v_r sum over G rows with a tail in r's column of s_g v_g q_g */
static void PFX_s_from_g(const double *q, double *out, const double *b)
{
  int i;
  for (i = 0; i < PFX_nS; ++i) PFX_acc[i] = 0.0;
  for (i = 0; i < PFX_nG; ++i) {
    int g = PFX_gr[i], c = PFX_TC[g];
    if (c >= 0 && PFX_fix[c] >= 0) PFX_acc[PFX_fix[c]] += PFX_gs[i] * PFX_TV[g] * q[i];
  }
  for (i = 0; i < PFX_nS; ++i) {
    double v = PFX_TV[PFX_sr[i]];
    out[i] = (b[i] - PFX_ss[i] * v * PFX_acc[i]) / (v * v);
  }
}

/* multipliers of the working set with its rows active */
static void PFX_multipliers(void)
{
  int i;
  PFX_back(PFX_t, PFX_lstG);
  for (i = 0; i < PFX_nS; ++i) PFX_tmp[i] = -PFX_bound(PFX_sr[i], PFX_ss[i]);
  PFX_s_from_g(PFX_lstG, PFX_lstS, PFX_tmp);
}

/* m_r . u */
static double PFX_row_dot(int r, const double *u)
{
  double v = PFX_MD[r] ? PFX_dotn(PFX_M + r * PFX_NI, u, PFX_NI) : 0.0;
  if (PFX_TC[r] >= 0) v += PFX_TV[r] * u[PFX_TC[r]];
  return v;
}

/* the most violated row for u outside the working set (-1: none beyond the tolerance; the
   working rows hold with equality up to rounding) */
static int PFX_violated(const double *u, double *side)
{
  int i, best = -1;
  double worst = PFX_PRIMAL_TOL;
  for (i = 0; i < PFX_NR; ++i) {
    double v;
    if (PFX_act[i]) continue;
    v = PFX_row_dot(i, u);
    if (v - PFX_bhi[i] > worst) { worst = v - PFX_bhi[i]; best = i; *side = 1.0; }
    if (PFX_blo[i] - v > worst) { worst = PFX_blo[i] - v; best = i; *side = -1.0; }
  }
  return best;
}

/* u = -sum lam_i s_i m_i */
static void PFX_primal(double *u)
{
  int i, k;
  for (k = 0; k < PFX_NV; ++k) u[k] = 0.0;
  for (i = 0; i < PFX_nG; ++i) {
    int r = PFX_gr[i];
    double c = -PFX_lamG[i] * PFX_gs[i];
    if (PFX_MD[r]) {
      const double *m = PFX_M + r * PFX_NI;
      for (k = 0; k < PFX_NI; ++k) u[k] += c * m[k];
    }
    if (PFX_TC[r] >= 0) u[PFX_TC[r]] += c * PFX_TV[r];
  }
  for (i = 0; i < PFX_nS; ++i) {
    int r = PFX_sr[i];
    u[PFX_TC[r]] -= PFX_lamS[i] * PFX_ss[i] * PFX_TV[r];
  }
}

/* add row r of side s; when it depends on the working set, shift multiplier weight onto it
   (the primal point stays) until a row of the set leaves, as in DAQP's singular case.  The
   test of dependence is the same for a simple row: appending it to G's factor (it is then
   moved to S) */
static int PFX_add(int r, double s, int *iter)
{
  double lr = 0.0;
  if (PFX_SIMPLE[r] && PFX_fix[PFX_TC[r]] >= 0) return 0;   /* its column is taken */
  while (!PFX_append(r, s)) {
    int i, n = PFX_nG, block = -1, c = PFX_TC[r];
    double t = INFINITY;
    /* q: s m_r = sum q_i s_i m_i over G (free coordinates) and S (fixed ones) */
    PFX_back(PFX_L + n * PFX_NV, PFX_lstG);
    for (i = 0; i < PFX_nS; ++i)
      PFX_tmp[i] = PFX_ss[i] * PFX_TV[PFX_sr[i]] * (PFX_TC[PFX_sr[i]] == c ? s * PFX_TV[r] : 0.0);
    PFX_s_from_g(PFX_lstG, PFX_lstS, PFX_tmp);
    for (i = 0; i < PFX_nS; ++i)
      if (PFX_lstS[i] > 1e-14 && PFX_lamS[i] / PFX_lstS[i] < t) {
        t = PFX_lamS[i] / PFX_lstS[i];
        block = i;
      }
    for (i = 0; i < n; ++i)
      if (PFX_lstG[i] > 1e-14 && PFX_lamG[i] / PFX_lstG[i] < t) {
        t = PFX_lamG[i] / PFX_lstG[i];
        block = PFX_nS + i;
      }
    if (block < 0 || ++*iter > PFX_MAX_ITER) return 0;   /* infeasible or the cap */
    for (i = 0; i < PFX_nS; ++i) PFX_lamS[i] -= t * PFX_lstS[i];
    for (i = 0; i < n; ++i) PFX_lamG[i] -= t * PFX_lstG[i];
    lr += t;
    if (!PFX_drop(block)) return 0;
  }
  if (PFX_SIMPLE[r]) {
    PFX_nG--;                                 /* independent: it belongs in S */
    PFX_act[r] = 0;
    return PFX_add_s(r, s, lr);
  }
  PFX_forward(PFX_nG - 1);
  PFX_lamG[PFX_nG - 1] = lr;
  return 1;
}

/* empty working set */
static void PFX_clear(void)
{
  int c;
  PFX_nS = PFX_nG = 0;
  for (c = 0; c < PFX_NV; ++c) PFX_fix[c] = -1;
  for (c = 0; c < PFX_NR; ++c) PFX_act[c] = 0;
}

/* the cold start's working set (the rows that are nearly always active), factored; it does
   not depend on the bounds, so PFX_init calls it before the first sample */
static void PFX_seed(void)
{
  int i;
  PFX_clear();
  for (i = 0; i < PFX_NSEED; ++i) {
    int r = PFX_SEED[i];
    if (!(PFX_SIMPLE[r] ? PFX_add_s(r, -1.0, 0.0) : PFX_append(r, -1.0))) { PFX_clear(); return; }
  }
}

/* the most negative multiplier of the working set (-1: none) */
static int PFX_most_negative(void)
{
  int i, worst = -1;
  double most = 0.0;
  for (i = 0; i < PFX_nS; ++i)
    if (PFX_lstS[i] < most) { most = PFX_lstS[i]; worst = i; }
  for (i = 0; i < PFX_nG; ++i)
    if (PFX_lstG[i] < most) { most = PFX_lstG[i]; worst = PFX_nS + i; }
  return worst;
}

/* lam = lstar */
static void PFX_take(void)
{
  int i;
  for (i = 0; i < PFX_nS; ++i) PFX_lamS[i] = PFX_lstS[i];
  for (i = 0; i < PFX_nG; ++i) PFX_lamG[i] = PFX_lstG[i];
}

/* hot start: the factor of the last sample's working set is still valid (it depends on the
   rows and sides only, not on the bounds); drop rows until its multipliers are >= 0.  Cold
   (empty set, after a failure): start from the seed */
static int PFX_hot_start(int *iter)
{
  if (PFX_nS + PFX_nG == 0) PFX_seed();
  PFX_forward(0);
  for (;;) {
    int worst;
    PFX_multipliers();
    worst = PFX_most_negative();
    if (worst < 0) break;
    if (++*iter > PFX_MAX_ITER || !PFX_drop(worst)) return 0;
  }
  PFX_take();
  return 1;
}

/* the step towards lstar: the blocking entry (-1: none, full step) and its fraction */
static int PFX_blocking(double *alpha)
{
  int i, block = -1;
  *alpha = 1.0;
  for (i = 0; i < PFX_nS; ++i)
    if (PFX_lstS[i] < 0.0) {
      double a = PFX_lamS[i] / (PFX_lamS[i] - PFX_lstS[i]);
      if (a < *alpha) { *alpha = a; block = i; }
    }
  for (i = 0; i < PFX_nG; ++i)
    if (PFX_lstG[i] < 0.0) {
      double a = PFX_lamG[i] / (PFX_lamG[i] - PFX_lstG[i]);
      if (a < *alpha) { *alpha = a; block = PFX_nS + i; }
    }
  return block;
}

/* solve; u receives the minimiser; returns the working-set changes, or -1 (iteration cap
   or a dependent row: the caller applies its fallback and the working set is cleared) */
static int PFX_das(const double *lo, const double *hi, double *u)
{
  int i, iter = 0;
  double side = 1.0;
  PFX_blo = lo;
  PFX_bhi = hi;
  if (!PFX_hot_start(&iter)) { PFX_clear(); return -1; }
  for (;;) {
    int r;
    PFX_primal(u);
    r = PFX_violated(u, &side);
    if (r < 0) return iter;
    if (++iter > PFX_MAX_ITER) { PFX_clear(); return -1; }
    if (!PFX_add(r, side, &iter)) { PFX_clear(); return -1; }
    for (;;) {
      double alpha;
      int block;
      PFX_multipliers();
      block = PFX_blocking(&alpha);
      if (block < 0) break;
      for (i = 0; i < PFX_nS; ++i) PFX_lamS[i] += alpha * (PFX_lstS[i] - PFX_lamS[i]);
      for (i = 0; i < PFX_nG; ++i) PFX_lamG[i] += alpha * (PFX_lstG[i] - PFX_lamG[i]);
      if (++iter > PFX_MAX_ITER || !PFX_drop(block)) { PFX_clear(); return -1; }
    }
    PFX_take();
  }
}
"""
