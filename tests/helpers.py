"""Test-only helpers (no physics references here: see references.py)."""
import casadi as ca
import numpy as np


def integrate(model, x0, t_final, tau, n_out=11, tol=1e-12):
    """Integrate the model's forward dynamics with CVODES at tight tolerances.

    ``tau`` is a constant torque vector, or a callable of the casadi time symbol.

    Returns the output grid and the states (n_out, nx), first row x0.
    """
    xm, um = ca.MX.sym("x", model.nx), ca.MX.sym("u", model.n_joints)
    if callable(tau):  # a torque history tau(t) written with casadi operations
        t = ca.MX.sym("t")
        dae = {"t": t, "x": xm, "p": um, "ode": model.forward_dynamics(xm, tau(t))}
        tau = np.zeros(model.n_joints)
    else:
        dae = {"x": xm, "p": um, "ode": model.forward_dynamics(xm, um)}
    grid = np.linspace(0, t_final, n_out)
    F = ca.integrator("F", "cvodes", dae, 0.0, grid[1:],
                      {"abstol": tol, "reltol": tol, "max_num_steps": 200000})
    xs = np.array(F(x0=x0, p=tau)["xf"]).T
    return grid, np.vstack([x0, xs])


def relative_energy_drift(model, xs):
    """max |E - E0| over the run divided by the largest kinetic energy reached."""
    E = np.array([[float(v) for v in model.energies(x)] for x in xs])
    total = E.sum(axis=1)
    return np.max(np.abs(total - total[0])) / np.max(E[:, 0]), E
