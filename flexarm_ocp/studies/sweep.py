"""``fa.sweep``: run a study's cases (on Dask or serially) into a resumable results file."""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass, field

from ..core.errors import FlexarmError
from . import engine
from .cases import expand
from .store import RowStore
from .study import Study, load_study
from .tasks import cached_model, payload, plan_move


@dataclass(eq=False)
class SweepResult:
    """The rows of a study.

    Attributes
    ----------
    study : Study
        The study run.
    rows : list of dict
        One per case, sorted by case: ``case``, ``case_key``, ``case_status``, the inputs, the
        task's figures, ``case_time_s``, ``case_error``.
    columns : list of str
        Column order of the file.
    out : str or None
        The results file.
    engine : str
        What ran the cases.
    wall_time : float
        Seconds for the whole sweep (this run).
    ran, resumed : int
        Cases run now, and cases found finished in the file.
    """

    study: Study
    rows: list
    columns: list
    out: str = None
    engine: str = ""
    wall_time: float = 0.0
    ran: int = 0
    resumed: int = 0
    extra: dict = field(default_factory=dict)

    def count(self, status) -> int:
        """How many cases have a status.

        Parameters
        ----------
        status : str
            ``"ok"``, ``"failed"`` or ``"error"``.

        Returns
        -------
        int
        """
        return sum(r["case_status"] == status for r in self.rows)

    def column(self, name) -> list:
        """One column's values, by case.

        Parameters
        ----------
        name : str
            Column name.

        Returns
        -------
        list
        """
        return [r.get(name) for r in self.rows]

    def summary(self) -> dict:
        """The JSON report of ``flexarm sweep --json``.

        Returns
        -------
        dict
        """
        return {"status": "ok", "study": self.study.source, "task": self.study.task,
                "arm": self.study.arm_label, "varied": self.study.varied(),
                "cases": len(self.rows), "ran": self.ran, "resumed": self.resumed,
                "ok": self.count("ok"), "failed": self.count("failed"),
                "error": self.count("error"), "engine": self.engine,
                "wall_time_s": self.wall_time, "out": self.out, **self.extra}

    def plot(self, path, figure=None):
        """Draw the study's standard picture (:func:`.plots.plot_study`).

        Parameters
        ----------
        path : str
            Image file.
        figure : str, optional
            Column to draw (default: the task's headline figure).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots import plot_study   # matplotlib: only when a picture is asked for
        return plot_study(self.rows, list(self.study.grid) + list(self.study.zip), path,
                          self.study.task, sampled=list(self.study.sample), figure=figure)


def sweep(study, grid=None, *, arm="paper", options=None, zip=None, sample=None, out=None,
          workers=None, scheduler=None, client=None, fresh=False, progress=None,
          plot=None, figure=None) -> SweepResult:
    """Run every case of a study; rows are written to ``out`` as cases finish.

    Parameters
    ----------
    study : Study, str, os.PathLike or dict
        A :class:`Study`, a study file, a dict with the study file's keys, or a task name
        (``"modes"``, ``"simulate"``, ``"plan"``, ``"lqr"``, ``"sensitivity"``, ``"identify"``)
        with ``grid``.
    grid : dict, optional
        With a task name: the ``[vary]`` table (quantity -> list or ``"start:stop:count"``).
    arm : str, optional
        With a task name: preset or arm file.
    options, zip, sample : dict, optional
        With a task name: the ``[options]``, ``[zip]`` and ``[sample]`` tables.
    out : str, optional
        Results file (``.csv``, or ``.parquet`` with pyarrow); an existing one is resumed:
        its finished cases are not run again.  Default: rows kept in memory only.
    workers : int, optional
        Worker processes of a local Dask cluster (default: the cores); 1 runs serially
        without Dask.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    client : distributed.Client, optional
        A client of a running cluster.
    fresh : bool, optional
        Start over: replace ``out`` instead of resuming it.
    progress : callable, optional
        ``progress(done, total, failed, errors, elapsed_s, left_s)`` after each case
        (``left_s`` None until one case ran).
    plot : str, optional
        Also draw the standard picture there.
    figure : str, optional
        Column the picture shows.

    Returns
    -------
    SweepResult
    """
    t0 = time.perf_counter()
    if isinstance(study, str) and not study.endswith(".toml") and grid is not None:
        study = {"arm": arm, "task": study, "options": options or {}, "vary": grid,
                 **({"zip": zip} if zip else {}), **({"sample": sample} if sample else {})}
    if not isinstance(study, Study):
        study = load_study(study)
    if study.task == "sensitivity" and "plan" in study.options and not study.move_digest:
        text = json.dumps(study.options["plan"], sort_keys=True)
        study.move_digest = "plan:" + hashlib.sha256(text.encode()).hexdigest()[:16]
    cases = expand(study)
    params = {k for k in study.varied() if study.is_parameter(k)}
    with tempfile.TemporaryDirectory() as scratch:
        path = out if out is not None else os.path.join(scratch, "rows.csv")
        store = RowStore(path, {c.key: c.index for c in cases}, study.varied(), fresh=fresh)
        todo = [c for c in cases if c.key not in store.done()]
        shared = _shared(study, out or os.path.join(scratch, "move.csv")) if todo else None
        store.start()
        counts = {"done": len(cases) - len(todo), "failed": 0, "error": 0, "ran": 0}
        t_run = time.perf_counter()

        def on_row(row):
            row = store.add(row)
            counts["done"] += 1
            counts["ran"] += 1
            if row["case_status"] in ("failed", "error"):
                counts[row["case_status"]] += 1
            if progress is not None:
                el = time.perf_counter() - t_run
                left = el / counts["ran"] * (len(cases) - counts["done"])
                progress(counts["done"], len(cases), counts["failed"], counts["error"],
                         el, left)
        try:
            where = engine.run([payload(study, c, params) for c in todo], on_row,
                               workers=workers, scheduler=scheduler, client=client,
                               shared=shared)
        finally:
            store.finish()   # also after Ctrl-C: the rows so far, sorted
        res = SweepResult(study=study, rows=store.sorted_rows(), columns=list(store.columns),
                          out=out, engine=where, wall_time=time.perf_counter() - t0,
                          ran=counts["ran"], resumed=len(cases) - len(todo))
    if plot:
        res.plot(plot, figure=figure)
        res.extra["plot"] = plot
    return res


def _shared(study, out):
    """The sensitivity task's move as plain data (read from its CSV, or planned once on the
    nominal arm and written to ``<out>.move.csv``); None for the other tasks."""
    if study.task != "sensitivity":
        return None
    from ..io.trajectory_csv import read_columns   # numpy-backed CSV reading: this task only
    from ..model.arm import Arm   # the arm class, to rebuild the nominal arm
    from ..shaping.sensitivity import move_from_csv   # checks the move like the command
    o = study.options
    arm = Arm.from_dict(study.arm)
    if o.get("elements") is not None:
        arm = arm.with_elements(o["elements"])
    model = cached_model(json.dumps(arm.to_dict(), sort_keys=True),
                         True if o.get("stiffening") is None else o["stiffening"], o.get("modes"))
    if "plan" in o:
        p, _ = plan_move(model, o["plan"])
        if not p.success:
            raise FlexarmError(f"study {study.source}: the nominal move (option plan) could "
                               f"not be planned: {p.message}")
        path = os.path.splitext(out)[0] + ".move.csv"
        p.to_csv(path)
    else:
        path = o["move"]
    move_from_csv(model, path)   # the same checks as 'flexarm sensitivity'
    n = model.n_joints
    names = ["t"] + [f"theta{i}" for i in range(1, n + 1)] + [f"tau{i}" for i in range(1, n + 1)]
    cols = read_columns(path, names, what=f"move {path!r}", min_rows=2)
    data = {"t": cols["t"].tolist(), "label": str(o.get("move", path)),
            "theta": [[float(cols[f"theta{i}"][k]) for i in range(1, n + 1)]
                      for k in range(cols["t"].size)],
            "tau": [[float(cols[f"tau{i}"][k]) for i in range(1, n + 1)]
                    for k in range(cols["t"].size)]}
    return {"digest": study.move_digest, "json": json.dumps(data)}
