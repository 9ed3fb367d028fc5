"""Trajectory results shared by simulation and planning: data, derived quantities, CSV/NPZ I/O.

CSV layout (DESIGN §4), one header row then one row per time:
``t``, joint angles ``theta1…``, joint rates ``dtheta1…``, elastic coordinates ``w1_2, wp1_2, …``,
their rates ``dw1_2, dwp1_2, …``, torques ``tau1…``, ``tip_x``, ``tip_y``, ``tip_deflection``.
Every file is written atomically: into a temporary file of the same directory, then
``os.replace``d over the target, so a failed write never leaves a truncated file.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from numbers import Integral, Real

import numpy as np

from .errors import ModelInputError


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path`` (same suffix); replace ``path`` with it on success.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name.

    Yields
    ------
    str
        The temporary file to write.  On an exception it is removed and ``path`` is untouched.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{base}.", suffix=os.path.splitext(base)[1])
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal rights
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _column_order(state_names, joint_indices, nq):
    """Permutation of the state into CSV order: joints, joint rates, elastic, elastic rates."""
    j = list(joint_indices)
    e = [i for i in range(nq) if i not in j]
    return j + [nq + i for i in j] + e + [nq + i for i in e]


def write_trajectory_csv(path, t, x, tau, model=None, *, state_names=None, input_names=None,
                         joint_indices=None, tip_position=None, tip_deflection=None):
    """Write a trajectory as CSV in the column layout of DESIGN §4, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    t : array_like (N,)
        Times (s).
    x : array_like (N, nx)
        States in the model's order [q; q̇].
    tau : array_like (N, n_joints)
        Joint torques (N m).
    model : FlexibleArmModel, optional
        Supplies the names, the joint indices and (through ``model.tip``) the tip columns
        when they are not given.
    state_names, input_names, joint_indices, tip_position, tip_deflection : optional
        Override what ``model`` would supply; required when ``model`` is None.
    """
    t = np.asarray(t, float).ravel()
    x = np.asarray(x, float).reshape(t.size, -1)
    tau = np.asarray(tau, float).reshape(t.size, -1)
    if model is not None:
        state_names = state_names or model.state_names
        input_names = input_names or model.input_names
        joint_indices = model.joint_indices if joint_indices is None else joint_indices
        if tip_position is None or tip_deflection is None:
            tip_position, tip_deflection = _tip(model, x)
    if any(v is None for v in (state_names, input_names, joint_indices, tip_position,
                                tip_deflection)):
        raise ModelInputError("write_trajectory_csv needs a model or every name and tip array")
    nq = x.shape[1] // 2
    perm = _column_order(state_names, joint_indices, nq)
    cols = ["t"] + [state_names[i] for i in perm] + list(input_names) + [
        "tip_x", "tip_y", "tip_deflection"]
    data = np.column_stack([t, x[:, perm], tau, np.asarray(tip_position).reshape(-1, 2),
                            np.asarray(tip_deflection).ravel()])
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        np.savetxt(fh, data, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")


def read_trajectory_csv(path):
    """Read a CSV written by :func:`write_trajectory_csv`.

    Returns
    -------
    dict
        ``t``, ``x`` (model state order), ``tau``, ``tip_position``, ``tip_deflection``,
        ``state_names``, ``input_names``, ``joint_indices``.

    Raises
    ------
    ModelInputError
        If the file is missing or its columns do not follow the layout.
    """
    src = os.fspath(path)
    try:
        with open(src) as fh:
            header = fh.readline().strip().split(",")
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except OSError as exc:
        raise ModelInputError(f"{src}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ModelInputError(f"{src}: not a numeric CSV: {exc}") from None
    if header[:1] != ["t"] or header[-3:] != ["tip_x", "tip_y", "tip_deflection"]:
        raise ModelInputError(f"{src}: columns must start with 't' and end with tip_x, tip_y, "
                              "tip_deflection")
    if data.size == 0:
        data = np.zeros((0, len(header)))
    if data.shape[1] != len(header):
        raise ModelInputError(f"{src}: {data.shape[1]} values per row for {len(header)} columns")
    taus = [i for i, n in enumerate(header) if re.fullmatch(r"tau\d+", n)]
    if not taus:
        raise ModelInputError(f"{src}: no torque columns tau1, tau2, ...")
    states = header[1:taus[0]]
    joints = [n for n in states if re.fullmatch(r"theta\d+", n)]
    rest = [n for n in states if n not in joints and n not in ["d" + j for j in joints]]
    ne = len(rest) // 2
    coords, rates = rest[:ne], rest[ne:]
    if not joints or rates != ["d" + c for c in coords] or len(states) != 2 * (len(joints) + ne):
        raise ModelInputError(f"{src}: state columns must be theta*, dtheta*, the elastic "
                              "coordinates, then their rates with a 'd' prefix")
    order = []
    for j in joints:  # model order: link by link, the joint angle then its elastic coordinates
        link = j[5:]
        order += [j] + [c for c in coords if re.fullmatch(rf"[A-Za-z]+{link}_\w+", c)]
    if sorted(order) != sorted(joints + coords):
        raise ModelInputError(f"{src}: cannot tell which link every elastic column belongs to")
    names = order + ["d" + n for n in order]
    col = {n: i for i, n in enumerate(header)}
    return {"t": data[:, 0], "x": data[:, [col[n] for n in names]],
            "tau": data[:, taus], "tip_position": data[:, -3:-1], "tip_deflection": data[:, -1],
            "state_names": names, "input_names": [header[i] for i in taus],
            "joint_indices": np.array([order.index(j) for j in joints])}


def _tip(model, x):
    n = x.shape[0]
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0)
    pos, _, defl, _ = model.tip.map(n)(x.T)
    return np.array(pos).T, np.array(defl).ravel()


class SimulationResult:
    """A simulated trajectory and what can be derived from it.

    Attributes
    ----------
    t : ndarray (N,)
        Output times (s).
    x : ndarray (N, nx)
        States [q; q̇] in the model's order (``state_names``).
    tau : ndarray (N, n_joints)
        Applied (or, with prescribed joint motion, required) joint torques (N m).
    tip_position : ndarray (N, 2)
        World position of the last link's tip (m).
    tip_deflection : ndarray (N,)
        Elastic tip deflection in the last link's frame (m).
    energies : ndarray (N, 3)
        Kinetic, gravity and elastic energy T, V_g, V_e (J); NaN when read without a model.
    success : bool
        False when the run stopped early; ``message`` says when and why.
    message : str
    wall_time : float
        Seconds spent in :func:`~flexarm_ocp.simulate.simulate`.
    steps : int
        Integrator steps (the number of samples when the integrator does not report them).
    model : FlexibleArmModel or None
    state_names, input_names : list of str
    stats : dict
        Method, tolerances and build time.
    """

    def __init__(self, t, x, tau, tip_position, tip_deflection, energies, state_names,
                 input_names, joint_indices, success=True, message="", wall_time=0.0, steps=0,
                 model=None, stats=None):
        self.t = np.asarray(t, float).ravel()
        n = self.t.size
        self.x = np.asarray(x, float).reshape(n, -1)
        self.tau = np.asarray(tau, float).reshape(n, -1)
        self.tip_position = np.asarray(tip_position, float).reshape(n, 2)
        self.tip_deflection = np.asarray(tip_deflection, float).reshape(n)
        self.energies = np.asarray(energies, float).reshape(n, 3)
        self.state_names, self.input_names = list(state_names), list(input_names)
        self.joint_indices = np.asarray(joint_indices, int)
        self.success, self.message = bool(success), str(message)
        self.wall_time, self.steps = float(wall_time), int(steps)
        self.model, self.stats = model, dict(stats or {})

    @classmethod
    def from_model(cls, model, t, x, tau, **meta):
        """Build a result, computing tip and energies with the model's CasADi functions."""
        x = np.asarray(x, float).reshape(len(t), model.nx)
        pos, defl = _tip(model, x)
        if x.shape[0]:
            energies = np.array(model.energies.map(x.shape[0])(x.T)).reshape(3, -1).T
        else:
            energies = np.zeros((0, 3))
        return cls(t, x, tau, pos, defl, energies, model.state_names, model.input_names,
                   model.joint_indices, model=model, **meta)

    # --------------------------------------------------------------- derived quantities
    @property
    def nq(self):
        """int: Number of generalized coordinates."""
        return self.x.shape[1] // 2

    @property
    def q(self):
        """ndarray (N, nq): Generalized coordinates."""
        return self.x[:, :self.nq]

    @property
    def dq(self):
        """ndarray (N, nq): Generalized rates."""
        return self.x[:, self.nq:]

    @property
    def joint_angles(self):
        """ndarray (N, n_joints): Joint angles θ_i (rad)."""
        return self.x[:, self.joint_indices]

    @property
    def total_energy(self):
        """ndarray (N,): T + V_g + V_e (J)."""
        return self.energies.sum(axis=1)

    @property
    def max_tip_deflection(self):
        """float: max |tip_deflection| over the run (m)."""
        return float(np.max(np.abs(self.tip_deflection), initial=0.0))

    def energy_drift(self):
        """Relative energy drift max_t |E(t) − E(0)| / max(max_t T(t), |E(0)|, 1e-12 J).

        E = T + V_g + V_e.  Meaningful as a conservation check for undamped, unforced runs;
        otherwise it measures the net work of torques and damping.  NaN without energies.
        """
        E = self.total_energy
        if E.size == 0 or not np.all(np.isfinite(E)):
            return float("nan")
        scale = max(float(np.max(self.energies[:, 0])), abs(E[0]), 1e-12)
        return float(np.max(np.abs(E - E[0])) / scale)

    def state_at(self, when):
        """State at a time (linear interpolation between samples) or at a sample index.

        Parameters
        ----------
        when : float or int
            Time in s (a float), or a sample index (an int).

        Returns
        -------
        ndarray (nx,)
        """
        if isinstance(when, Integral) and not isinstance(when, bool):
            if not -self.t.size <= when < self.t.size:
                raise ModelInputError(f"index {when} is outside 0..{self.t.size - 1}")
            return self.x[when].copy()
        if not isinstance(when, Real) or not self.t[0] - 1e-12 <= when <= self.t[-1] + 1e-12:
            raise ModelInputError(f"time {when!r} is outside the result's range "
                                  f"[{self.t[0]:g}, {self.t[-1]:g}] s")
        return np.array([np.interp(when, self.t, col) for col in self.x.T])

    def _need_model(self, what):
        if self.model is None:
            raise ModelInputError(f"{what} needs the model: pass model= when loading the result")
        return self.model

    def deflected_shape(self, when, points=21):
        """World-frame centre lines of every link at a time or sample index.

        Parameters
        ----------
        when : float or int
            Time in s (a float, interpolated) or a sample index (an int).
        points : int, optional
            Points per link.

        Returns
        -------
        list of ndarray (points, 2)
            One array per link, base to tip.
        """
        return self._need_model("deflected_shape").deflected_shape(self.state_at(when), points)

    def summary(self):
        """dict: t_final, steps, wall_time_s, max_tip_deflection_m, energy_drift, success and
        message (the keys of the CLI's JSON report)."""
        return {"t_final": float(self.t[-1]) if self.t.size else 0.0, "steps": self.steps,
                "wall_time_s": self.wall_time, "max_tip_deflection_m": self.max_tip_deflection,
                "energy_drift": self.energy_drift(), "success": self.success,
                "message": self.message}

    # ------------------------------------------------------------------------------ I/O
    def to_csv(self, path):
        """Write the CSV of DESIGN §4 (atomically)."""
        write_trajectory_csv(path, self.t, self.x, self.tau, state_names=self.state_names,
                             input_names=self.input_names, joint_indices=self.joint_indices,
                             tip_position=self.tip_position, tip_deflection=self.tip_deflection)

    @classmethod
    def from_csv(cls, path, model=None):
        """Read a CSV written by :meth:`to_csv`.

        Parameters
        ----------
        path : str or os.PathLike
        model : FlexibleArmModel, optional
            If given (its state names must match), energies are recomputed and shapes can be
            drawn; otherwise energies are NaN.
        """
        d = read_trajectory_csv(path)
        if model is not None:
            if d["state_names"] != list(model.state_names):
                raise ModelInputError(f"{os.fspath(path)}: its state columns do not match the "
                                      f"model ({model.nx} states {model.state_names[:3]}...)")
            return cls.from_model(model, d["t"], d["x"], d["tau"])
        n = d["t"].size
        return cls(d["t"], d["x"], d["tau"], d["tip_position"], d["tip_deflection"],
                   np.full((n, 3), np.nan), d["state_names"], d["input_names"],
                   d["joint_indices"])

    def to_npz(self, path):
        """Write every array and the metadata to a NumPy ``.npz`` file (atomically)."""
        meta = {"success": self.success, "message": self.message, "wall_time": self.wall_time,
                "steps": self.steps, "stats": self.stats}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, t=self.t, x=self.x, tau=self.tau, tip_position=self.tip_position,
                     tip_deflection=self.tip_deflection, energies=self.energies,
                     state_names=np.array(self.state_names), joint_indices=self.joint_indices,
                     input_names=np.array(self.input_names),
                     meta=np.array(json.dumps(meta, default=str)))

    @classmethod
    def from_npz(cls, path, model=None):
        """Read a file written by :meth:`to_npz`; ``model`` is attached if given."""
        try:
            with np.load(os.fspath(path), allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ModelInputError(f"{os.fspath(path)}: cannot read: {exc}") from None
        meta = json.loads(str(d.pop("meta")))
        return cls(d["t"], d["x"], d["tau"], d["tip_position"], d["tip_deflection"],
                   d["energies"], [str(s) for s in d["state_names"]],
                   [str(s) for s in d["input_names"]], d["joint_indices"], model=model, **meta)

    # -------------------------------------------------------------------------- figures
    def plot(self, path=None):
        """Joint angles, torques and tip deflection against time; see :func:`plots.plot_result`."""
        from .plots import plot_result
        return plot_result(self, path)

    def plot_shapes(self, times=None, path=None, points=41):
        """The deformed arm at chosen times; see :func:`plots.plot_shapes`."""
        from .plots import plot_shapes
        return plot_shapes(self, times, path, points=points)

    def animate(self, path, fps=30, points=21, max_frames=300):
        """Write an animation (GIF, or MP4 when ffmpeg exists); see :func:`plots.animate`."""
        from .plots import animate
        return animate(self, path, fps=fps, points=points, max_frames=max_frames)

    def __repr__(self):
        status = "ok" if self.success else "FAILED"
        end = self.t[-1] if self.t.size else 0.0
        return f"SimulationResult({self.t.size} samples, t = 0..{end:g} s, {status}: {self.message})"
