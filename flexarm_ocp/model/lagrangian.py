"""The nonlinear finite-element model of a flexible arm: kinematics, energies, Lagrange's equations.

Coordinates (docs/conventions.md §C2): link by link, the joint angle θ_i then the free nodal coordinates of
link i (w_2, w'_2, …, w_tip, w'_tip).  Link i's frame has absolute angle

    α_i = Σ_{k≤i} θ_k + Σ_{k<i} w'_k(L_k),

and its base sits at the deformed tip of link i-1.  A point at abscissa X of link i is at

    r = r_Oi + R(α_i) [X ; w_i(X)].

Because w_i(X) = N(X) w_i is linear in the nodal coordinates, every energy integral reduces to
the precomputed link integrals of :mod:`flexarm_ocp.model.fem` (exact, no quadrature error):

    T_i = ½ [ m |ṙ_O|² + 2 ṙ_O · R (α̇ S P + [0, a·ẇ]) + α̇² (J + wᵀ M w) + 2 α̇ b·ẇ + ẇᵀ M ẇ ],
    P   = [ρL²/2, a·w] (first moments),  S = [[0, -1], [1, 0]],  J = ρL³/3,
    V_g = g ( m r_O,y + [sin α, cos α] · P ),    V_e = ½ wᵀ K w.

With geometric stiffening (docs/formulation.md §F4) the link is inextensible: a point foreshortens by
s(X) = ½ ∫₀ˣ w'² dξ = ½ wᵀ G(X) w and sits at [X − s(X), w(X)].  Then P = [ρL²/2 − ½ wᵀA₀w,
a·w], the base-velocity term gains [−wᵀA₀ẇ, 0], the rotary term J + wᵀMw becomes
J − wᵀA₁w + wᵀMw, and the outboard links and the payload hang on the foreshortened tip
[L − ½ wᵀGw, w(L)].  To second order in the elastic coordinates this is the consistent
first-order theory of Kane, Ryan & Banerjee (J. Guidance 10(2), 1987), which gives the Southwell
stiffening Ω²(A₁ − M) of a rotating link.  With ``geometric_stiffening='exact'`` the kinetic
energy also keeps the exact higher-order terms of the inextensible kinematics, ∫ρs² (in the
rotary term), ∫ρṡ² and ∫ρ(wṡ − sẇ) (in the moment of the relative velocity), by 6-point
Gauss quadrature per element with s accumulated element by element (exact for the polynomial s
of the Hermite ansatz).  Then T = ½∫ρ|ṙ|² holds
exactly, so M(q) is positive definite at every configuration; dropping these terms, as the
first-order theory does, can make M indefinite for a link with no hub inertia and a large sag
(there a rigid rotation of the frame is nearly cancelled by a linear deflection, and along that
direction the dropped terms are of the same order as the kept ones).

Lagrange's equations are then formed by automatic differentiation:
M(q) = ∂²T/∂q̇², f = (∂p/∂q) q̇ − ∂T/∂q + ∂V/∂q + D q̇ with p = ∂T/∂q̇, and M q̈ + f = B τ.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .arm import Arm
from .presets import load_arm
from ..core.errors import ModelInputError
from ..core.validation import vector
from ..numerics.factorization import cholesky_solve
from ..numerics.fastcall import FastFunction
from .fem import element_foreshortening_quadrature, element_geometric, link_matrices
from .reduction import parse_modes, reduce_links
from .queries import ModelQueries

_S = np.array([[0.0, -1.0], [1.0, 0.0]])


def _sparse(A):
    """A constant matrix as a CasADi DM that stores only its nonzero entries, so that products
    with it carry no structural zeros into the SX graph (and the Jacobians stay sparse)."""
    return ca.sparsify(ca.DM(np.asarray(A, dtype=float)))


def _rot(alpha):
    """Planar rotation matrix R(α) as a CasADi SX 2x2."""
    c, s = ca.cos(alpha), ca.sin(alpha)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


class FlexibleArmModel(ModelQueries):
    """Fully nonlinear finite-element model of a planar flexible arm.

    Parameters
    ----------
    arm : Arm or str
        The arm description, or a preset name / TOML path passed to :func:`load_arm`.
    geometric_stiffening : bool or 'exact', optional
        Include the foreshortening of inextensible links (centrifugal stiffening): True keeps
        it to second order inside each link (consistent first-order theory, cheap); 'exact'
        also keeps the higher-order kinetic terms ∫ρs², ∫ρṡ², ∫ρ(wṡ − sẇ), so that M(q) is
        positive definite at every configuration (needed for a link without hub inertia under
        a large static sag), at about 20× the evaluation cost of the full FE model.
    modes : int or sequence of int, optional
        Replace each link's nodal coordinates by its first k clamped modes
        (see :mod:`flexarm_ocp.model.reduction`); one count for all links or one per link.
    elements : int or sequence of int, optional
        Override the number of elements of every link (or of each link).

    Attributes
    ----------
    arm : Arm
        The description the model was built from.
    q, dq : casadi.SX
        Generalized coordinates and rates (column vectors, ordering of docs/conventions.md §C2).
    x : casadi.SX
        State [q; dq].
    tau : casadi.SX
        Joint torques.
    kinetic_energy, gravity_energy, elastic_energy : casadi.SX
        Energies as scalar expressions of q and dq.
    mass_matrix : casadi.SX
        M(q) = ∂²T/∂q̇².
    bias : casadi.SX
        f(q, q̇): Coriolis/centrifugal, gravity, elastic, damping and friction terms.
    joint_indices : numpy.ndarray of int
        Position of each joint angle θ_i in q.
    elastic_slices : list of slice
        Position of each link's elastic coordinates in q.
    elastic_indices : numpy.ndarray of int
        Positions of all elastic coordinates in q, link by link.
    torque_limits : numpy.ndarray
        Each joint's torque limit from the arm description (N m; inf where none is given).
    input_matrix : numpy.ndarray
        B, shape (nq, n_joints): torque i acts on θ_i.
    forward_dynamics : casadi.Function
        (x, tau) -> xdot, with no symbolic inverse of M (docs/formulation.md §F5): an MX
        function (M from SX, then a numeric sparse LDL solve) for models of more than 8
        coordinates, an SX function with a symbolic Cholesky solve for smaller (modally
        reduced) ones.  Call it with numbers or CasADi symbols.
    implicit_dynamics : casadi.Function
        (x, a, tau) -> M a + f - B tau.
    energies : casadi.Function
        x -> (T, V_g, V_e).
    tip : casadi.Function
        x -> (tip position (2,), tip velocity (2,), tip elastic deflection, tip angle).
    xdot : FastFunction
        ``forward_dynamics`` evaluated on numpy arrays with about 1 µs of call overhead:
        ``model.xdot(x, tau)`` returns ẋ as an ndarray.
    """

    def __init__(self, arm, geometric_stiffening=False, modes=None, elements=None):
        if not isinstance(arm, Arm):
            arm = load_arm(arm)
        if elements is not None:
            arm = arm.with_elements(elements)
        if not (isinstance(geometric_stiffening, (bool, np.bool_))
                or geometric_stiffening == "exact"):
            raise ModelInputError(f"geometric_stiffening = {geometric_stiffening!r}: "
                                  "must be True, False or 'exact'")
        self.arm = arm
        self.exact_foreshortening = geometric_stiffening == "exact"
        self.geometric_stiffening = self.exact_foreshortening or bool(geometric_stiffening)
        full = [link_matrices(l.length, l.mass_per_length, l.EI, l.elements)
                for l in arm.links]
        self.full_links = full
        self.modes = parse_modes(modes, len(full), [lm.n_dof for lm in full])
        self.links = full if self.modes is None else reduce_links(arm, full, self.modes)
        self._layout()
        self._kinematics()
        self._energies()
        self._equations()
        self._functions()
        self._caches = {}

    # ------------------------------------------------------------------ layout
    def _layout(self):
        names, joint_idx, elastic = [], [], []
        k = 0
        for i, lm in enumerate(self.links, start=1):
            joint_idx.append(k)
            names.append(f"theta{i}")
            k += 1
            elastic.append(slice(k, k + lm.n_dof))
            if self.modes is None:
                for node in range(2, lm.n_elements + 2):
                    names += [f"w{i}_{node}", f"wp{i}_{node}"]
            else:
                names += [f"eta{i}_{j}" for j in range(1, lm.n_dof + 1)]
            k += lm.n_dof
        self.nq = k
        self.nx = 2 * k
        self.n_joints = len(self.links)
        self.joint_indices = np.array(joint_idx)
        self.elastic_slices = elastic
        self.elastic_indices = np.concatenate(
            [np.arange(self.nq)[s] for s in elastic]).astype(int)
        self.torque_limits = np.array([np.inf if k.torque_limit is None else float(k.torque_limit)
                                       for k in self.arm.links])
        for a in (self.joint_indices, self.elastic_indices, self.torque_limits):
            a.setflags(write=False)  # shared by every layer: never modified in place
        self.coordinate_names = names
        self.state_names = names + ["d" + n for n in names]
        self.input_names = [f"tau{i}" for i in range(1, self.n_joints + 1)]
        B = np.zeros((self.nq, self.n_joints))
        B[self.joint_indices, np.arange(self.n_joints)] = 1.0
        self.input_matrix = B

    # -------------------------------------------------------------- kinematics
    def _kinematics(self):
        self.q = ca.SX.sym("q", self.nq)
        self.dq = ca.SX.sym("dq", self.nq)
        self.x = ca.vertcat(self.q, self.dq)
        self.tau = ca.SX.sym("tau", self.n_joints)
        q = self.q
        r = ca.SX.zeros(2)
        alpha = ca.SX(0)
        prev_slope = ca.SX(0)
        self._bases, self._angles = [], []
        for i, lm in enumerate(self.links):
            alpha = alpha + prev_slope + q[self.joint_indices[i]]
            self._bases.append(r)
            self._angles.append(alpha)
            w = q[self.elastic_slices[i]]
            along = lm.length
            if self.geometric_stiffening:
                along = along - 0.5 * ca.bilin(_sparse(lm.G), w, w)  # foreshortened tip, s(L)
            r = r + ca.mtimes(_rot(alpha), ca.vertcat(along, ca.dot(lm.tip_w, w)))
            prev_slope = ca.dot(lm.tip_slope, w)
        self.tip_position = r
        self.tip_angle = alpha + prev_slope
        self.tip_deflection = ca.dot(self.links[-1].tip_w, q[self.elastic_slices[-1]])
        self.tip_velocity = ca.jtimes(r, q, self.dq)

    # ---------------------------------------------------------------- energies
    def _energies(self):
        q, dq, g = self.q, self.dq, self.arm.gravity
        T = ca.SX(0)
        Vg = ca.SX(0)
        Ve = ca.SX(0)
        for i, (lm, link) in enumerate(zip(self.links, self.arm.links)):
            w = q[self.elastic_slices[i]]
            dw = dq[self.elastic_slices[i]]
            rO, alpha = self._bases[i], self._angles[i]
            drO = ca.jtimes(rO, q, dq) if i > 0 else ca.SX.zeros(2)
            dalpha = ca.jtimes(alpha, q, dq)
            R = _rot(alpha)
            P = ca.vertcat(lm.first_moment, ca.dot(lm.a, w))   # ∫ρ p dX
            dP = ca.vertcat(0, ca.dot(lm.a, dw))                # ∫ρ ṗ dX
            rotary = lm.second_moment + ca.bilin(_sparse(lm.M), w, w)    # ∫ρ |p|² dX
            moment = ca.dot(lm.b, dw)                           # ∫ρ (p × ṗ) = ∫ρ X ẇ
            relative = ca.bilin(_sparse(lm.M), dw, dw)                   # ∫ρ |ṗ|²
            if self.geometric_stiffening:
                P[0] -= 0.5 * ca.bilin(_sparse(lm.A0), w, w)             # −∫ρ s
                dP[0] -= ca.bilin(_sparse(lm.A0), w, dw)                 # −∫ρ ṡ
                rotary -= ca.bilin(_sparse(lm.A1), w, w)                 # −2∫ρ X s
            if self.exact_foreshortening:
                s2, sd2, cross = _foreshortening_terms(lm, w, dw)
                rotary += s2                                    # +∫ρ s²
                relative += sd2                                 # +∫ρ ṡ²
                moment += cross                                 # +∫ρ (w ṡ − s ẇ)
            v_rel = dalpha * ca.mtimes(_S, P) + dP
            T += 0.5 * (lm.mass * ca.sumsqr(drO) + 2 * ca.dot(drO, ca.mtimes(R, v_rel))
                        + dalpha**2 * rotary + 2 * dalpha * moment + relative)
            Vg += g * (lm.mass * rO[1] + ca.sin(alpha) * P[0] + ca.cos(alpha) * P[1])
            Ve += 0.5 * ca.bilin(_sparse(lm.K), w, w)
            # hub (motor) at joint i: point mass at the base, rotor turning with the link frame
            if link.hub_mass:
                T += 0.5 * link.hub_mass * ca.sumsqr(drO)
                Vg += g * link.hub_mass * rO[1]
            if link.hub_inertia:
                T += 0.5 * link.hub_inertia * dalpha**2
        pay = self.arm.payload
        dtip_angle = ca.jtimes(self.tip_angle, q, dq)
        # zero coefficients are skipped: SX keeps 0·f(q) in the graph, and the payload terms
        # would make the mass matrix structurally dense in modal coordinates
        if pay.mass:
            T += 0.5 * pay.mass * ca.sumsqr(self.tip_velocity)
            Vg += g * pay.mass * self.tip_position[1]
        if pay.inertia:
            T += 0.5 * pay.inertia * dtip_angle**2
        self.kinetic_energy = T
        self.gravity_energy = Vg
        self.elastic_energy = Ve

    # --------------------------------------------------------------- equations
    def _equations(self):
        q, dq = self.q, self.dq
        T = self.kinetic_energy
        V = self.gravity_energy + self.elastic_energy
        p = ca.gradient(T, dq)
        self.mass_matrix = ca.jacobian(p, dq)
        D = np.zeros((self.nq, self.nq))
        for i, (lm, link) in enumerate(zip(self.links, self.arm.links)):
            j = self.joint_indices[i]
            D[j, j] = link.joint_friction
            s = self.elastic_slices[i]
            D[s, s] = link.damping * lm.K  # stiffness-proportional structural damping
        self.damping_matrix = D
        self.bias = (ca.jtimes(p, q, dq) - ca.gradient(T, q) + ca.gradient(V, q)
                     + ca.mtimes(_sparse(D), dq))

    def _functions(self):
        x, tau = self.x, self.tau
        a = ca.SX.sym("a", self.nq)
        B = ca.DM(self.input_matrix)
        M, f = self.mass_matrix, self.bias
        resid = ca.mtimes(M, a) + f - ca.mtimes(B, tau)
        self.implicit_dynamics = ca.Function("implicit_dynamics", [x, a, tau], [resid],
                                             ["x", "a", "tau"], ["residual"])
        Mc, rhs = ca.cse([M, ca.mtimes(B, tau) - f])  # merge repeated subexpressions
        self.mass_and_rhs = ca.Function("mass_and_rhs", [x, tau], [Mc, rhs],
                                        ["x", "tau"], ["M", "rhs"])
        # Forward dynamics: M is evaluated from SX, the linear solve is numeric (MX + sparse LDL),
        # which avoids forming a symbolic inverse of M (docs/formulation.md §F5).
        # Small (modally reduced) models instead get an SX Cholesky solve: a few hundred
        # operations, and no MX call overhead (about 8 µs per call).
        if self.nq <= _SYMBOLIC_SOLVE_MAX:
            acc = ca.cse(cholesky_solve(M, ca.mtimes(B, tau) - f))  # shared subexpressions
            self.forward_dynamics = ca.Function("forward_dynamics", [x, tau],
                                                [ca.vertcat(self.dq, acc)],
                                                ["x", "tau"], ["xdot"])
        else:
            xm = ca.MX.sym("x", self.nx)
            um = ca.MX.sym("tau", self.n_joints)
            Mm, rhs = self.mass_and_rhs(xm, um)
            acc = ca.solve(Mm, rhs, "ldl")  # M is symmetric positive definite
            self.forward_dynamics = ca.Function("forward_dynamics", [xm, um],
                                                [ca.vertcat(xm[self.nq:], acc)],
                                                ["x", "tau"], ["xdot"])
        self.energies = ca.Function("energies", [x],
                                    [self.kinetic_energy, self.gravity_energy,
                                     self.elastic_energy], ["x"], ["T", "Vg", "Ve"])
        self.tip = ca.Function("tip", [x], [self.tip_position, self.tip_velocity,
                                            self.tip_deflection, self.tip_angle],
                               ["x"], ["position", "velocity", "deflection", "angle"])
        self.xdot = FastFunction(self.forward_dynamics)
        self.potential_gradient = ca.Function(
            "potential_gradient", [self.q],
            [ca.gradient(self.gravity_energy + self.elastic_energy, self.q)])

    # ------------------------------------------------------------ deflected shape
    def deflected_shape(self, x, points=21):
        """World-frame points along every link's deformed centre line.

        Parameters
        ----------
        x : array_like, shape (nx,) or (nq,)
            State (or coordinates).
        points : int, optional
            Points per link, including both ends.

        Returns
        -------
        list of ndarray, each (points, 2)
            One array of (x, y) positions per link, base to tip.
        """
        x = np.asarray(x, dtype=float).ravel()
        qv = x[:self.nq] if x.size in (self.nq, self.nx) else vector(x, self.nq, "x", broadcast=False)
        points = int(points)
        if points < 2:
            raise ModelInputError(f"points = {points}: must be an integer >= 2")
        shapes = self.cache("deflected_shape")
        fn = shapes.get(points)
        if fn is None:
            outs = []
            for i, lm in enumerate(self.links):
                X = np.linspace(0.0, lm.length, points)
                N, _ = lm.interpolation(X)
                wi = self.q[self.elastic_slices[i]]
                w = ca.mtimes(ca.DM(N), wi)
                along = ca.DM(X)
                if self.geometric_stiffening:
                    Gs = lm.foreshortening(X)
                    along = along - 0.5 * ca.vertcat(*[ca.bilin(Gp, wi, wi) for Gp in Gs])
                R = _rot(self._angles[i])
                pts = ca.repmat(self._bases[i].T, points, 1) + ca.mtimes(
                    ca.horzcat(along, w), R.T)
                outs.append(pts)
            fn = ca.Function("deflected_shape", [self.q], outs)
            shapes[points] = fn
        res = fn(qv)
        res = res if isinstance(res, (list, tuple)) else [res]
        return [np.array(r) for r in res]

    def __repr__(self):
        extra = ""
        if self.geometric_stiffening:
            extra = ", geometric_stiffening=" + ("'exact'" if self.exact_foreshortening
                                                 else "True")
        if self.modes is not None:
            extra += f", modes={self.modes}"
        return (f"FlexibleArmModel({self.arm.name!r}, links={self.n_joints}, "
                f"elements={[lm.n_elements for lm in self.links]}, nq={self.nq}{extra})")


def _foreshortening_terms(lm, w, dw):
    """Exact higher-order integrals of the inextensible link's kinematics (SX).

    With s(X) = ½∫₀ˣ w'² dξ accumulated element by element (its value at each element's start
    plus the local ½ w_eᵀ G(x) w_e) and 6 Gauss points per element (exact, see
    :func:`~flexarm_ocp.model.fem.element_foreshortening_quadrature`).

    Returns
    -------
    s2, sd2, cross : SX
        ∫ρ s² dX, ∫ρ ṡ² dX and ∫ρ (w ṡ − s ẇ) dX.
    """
    n, l = lm.n_elements, lm.length / lm.n_elements
    _, wg, phi, Gx = element_foreshortening_quadrature(l)
    Ge = ca.DM(element_geometric(l))   # G over the whole element
    basis = ca.DM(lm.basis)
    wn = ca.vertcat(0, 0, ca.mtimes(basis, w))   # nodal values, clamped base first
    dwn = ca.vertcat(0, 0, ca.mtimes(basis, dw))
    s0, sd0 = ca.SX(0), ca.SX(0)
    s2, sd2, cross = ca.SX(0), ca.SX(0), ca.SX(0)
    for e in range(n):
        we, dwe = wn[2 * e:2 * e + 4], dwn[2 * e:2 * e + 4]
        for p in range(wg.size):
            G = ca.DM(Gx[p])
            sp = s0 + 0.5 * ca.bilin(G, we, we)
            sdp = sd0 + ca.bilin(G, we, dwe)
            wp, dwp = ca.dot(ca.DM(phi[p]), we), ca.dot(ca.DM(phi[p]), dwe)
            s2 += wg[p] * sp**2
            sd2 += wg[p] * sdp**2
            cross += wg[p] * (wp * sdp - sp * dwp)
        s0 = s0 + 0.5 * ca.bilin(Ge, we, we)
        sd0 = sd0 + ca.bilin(Ge, we, dwe)
    return lm.rho * s2, lm.rho * sd2, lm.rho * cross


#: models with at most this many coordinates solve M a = rhs symbolically (SX Cholesky)
_SYMBOLIC_SOLVE_MAX = 8
