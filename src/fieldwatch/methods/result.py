"""The result of a solve: arrays, cost, status, verification; saved to a run directory.

A run directory holds

- ``solution.json``: scenario name, method, success, status, message, the cost
  and its parts (``cost``, ``control_cost``, ``estimation_cost``,
  ``terminal_cost``), ``verification``, ``diagnostics`` and ``wall_time``;
- ``trajectory.csv``: header ``t,x,y,ux,uy,trace_MSigma``, rows from t0 to tf (a team
  of m robots: ``t,x1,y1,…,xm,ym,ux1,uy1,…,uxm,uym,trace_MSigma``);
- ``solution.npz``: the full time-first arrays;
- ``scenario.toml``: the scenario solved, so that the run can be re-checked,
  plotted or simulated on its own.

:meth:`Solution.save` writes all of them, and the marker ``.fieldwatch-run``,
into a fresh temporary directory beside the target and renames it into place
(:mod:`fieldwatch.rundir`): an interrupted or failed save leaves no
half-written run directory, and only a run directory is ever replaced.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.problem import Problem
from ..model.riccati import Evaluation
from ..rundir import write_run_dir
from .contract import Status, Verification

ARRAY_NAMES = ("t", "p", "u", "Sigma", "Lam", "lam", "trace_MSigma", "H")
COST_KEYS = ("cost", "control_cost", "estimation_cost", "terminal_cost")


@dataclass(frozen=True, eq=False)
class Solution:
    """A trajectory returned by a solver, with what is needed to trust it.

    Attributes
    ----------
    scenario : str
        Name of the problem solved.
    method : str
        ``"indirect"``, ``"direct"``, ``"auto"``, a baseline's name...
    success : bool
        True only when the answer passed verification (``status`` is VERIFIED).
    status : Status
        How the solve ended (:class:`~fieldwatch.methods.contract.Status`).
    message : str
        What happened, and on failure what to try.
    t : ndarray, shape (N,)
    p, u : ndarray, shape (N, 2), or (N, m, 2) for a team of m robots
    Sigma : ndarray, shape (N, n, n)
    trace_MSigma : ndarray, shape (N,)
    Lam : ndarray, shape (N, n, n), optional
        Costate of Σ (indirect solver; estimated from multipliers for direct).
    lam : ndarray, shape (N, 2), optional
        Costate of p.
    H : ndarray, shape (N,), optional
        Hamiltonian (8) along the solution.
    cost, control_cost, estimation_cost, terminal_cost : float
        As re-computed by the evaluator (:func:`fieldwatch.model.judge.evaluate`).
    verification : dict
        Figures checked on the answer (residuals, cost agreement, Hamiltonian
        drift, ``‖u(tf)‖``, smallest eigenvalue of Σ...), and under ``"kind"`` the kind
        of check they come from; :attr:`checked` is the typed view.
    diagnostics : dict
        JSON-able record of what the solver tried (candidates, continuation).
    wall_time : float
        Seconds.
    """

    scenario: str
    method: str
    success: bool
    status: int
    message: str
    t: np.ndarray
    p: np.ndarray
    u: np.ndarray
    Sigma: np.ndarray
    trace_MSigma: np.ndarray
    cost: float
    control_cost: float
    estimation_cost: float
    terminal_cost: float
    Lam: np.ndarray | None = None
    lam: np.ndarray | None = None
    H: np.ndarray | None = None
    verification: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0

    @property
    def checked(self) -> Verification:
        """The verification, typed: its kind, its figures, what failed."""
        return Verification.of(self.verification)

    def __post_init__(self) -> None:
        try:
            status = Status(int(self.status))
        except ValueError:
            known = [int(s) for s in Status]
            raise ValueError(f"status must be one of {known}; got {self.status!r}") from None
        object.__setattr__(self, "status", status)
        if bool(self.success) != (status is Status.VERIFIED):
            raise ValueError(f"success = {self.success} does not match status {status.name}")

    @classmethod
    def from_evaluation(
        cls,
        problem: Problem,
        method: str,
        status: Status,
        message: str,
        evaluation: Evaluation | None,
        *,
        t: np.ndarray | None = None,
        p: np.ndarray | None = None,
        u: np.ndarray | None = None,
        Sigma: np.ndarray | None = None,
        Lam: np.ndarray | None = None,
        lam: np.ndarray | None = None,
        H: np.ndarray | None = None,
        kind: str,
        verification: dict[str, Any] | None = None,
        diagnostics: dict[str, Any] | None = None,
        wall_time: float = 0.0,
    ) -> Solution:
        """A method's result: its trajectory, with the cost from the evaluator's verdict.

        This is the one place a result is built. The cost and its parts are
        always ``evaluation``'s (the judge's, never the method's own); with
        ``evaluation`` None (not re-costed: the time limit) they are NaN.
        ``t``, ``p``, ``u`` default to the evaluation's samples, ``Sigma``
        to its ``Σ`` (a NaN view, costing no memory, when there is none);
        ``trace_MSigma`` follows ``Sigma``. ``success`` is ``status is
        Status.VERIFIED``. ``kind`` is the kind of verification the figures come from
        (:data:`~fieldwatch.methods.contract.VERIFICATION_KINDS`, or the method's own),
        recorded as ``verification["kind"]``.
        """
        ev = evaluation
        if ev is None and (t is None or p is None or u is None):
            raise ValueError("without an evaluation, t, p and u must be given")
        t = ev.t if t is None else t
        p = ev.p if p is None else p
        u = ev.u if u is None else u
        if Sigma is not None:
            trace = np.einsum("ij,kji->k", np.asarray(problem.M), Sigma)
        elif ev is not None:
            Sigma, trace = ev.Sigma, ev.trace_MSigma
        else:
            nan = float("nan")
            Sigma = np.broadcast_to(nan, (np.size(t), problem.n, problem.n))  # a view
            trace = np.full(np.size(t), nan)
        parts = ev.parts() if ev is not None else dict.fromkeys(COST_KEYS, float("nan"))
        return cls(
            scenario=problem.name,
            method=method,
            success=status is Status.VERIFIED,
            status=status,
            message=message,
            t=t,
            p=p,
            u=u,
            Sigma=Sigma,
            trace_MSigma=trace,
            Lam=Lam,
            lam=lam,
            H=H,
            verification={**(verification or {}), "kind": str(kind)},
            diagnostics=dict(diagnostics or {}),
            wall_time=float(wall_time),
            **parts,
        )

    @classmethod
    def nothing(
        cls,
        problem: Problem,
        method: str,
        status: Status,
        message: str,
        *,
        diagnostics: dict[str, Any] | None = None,
        wall_time: float = 0.0,
    ) -> Solution:
        """A failed solve with no trajectory worth returning: empty arrays, NaN costs."""
        empty2 = np.empty((0, 2))
        return cls.from_evaluation(
            problem,
            method,
            status,
            message,
            None,
            t=np.empty(0),
            p=empty2,
            u=empty2,
            Sigma=np.empty((0, problem.n, problem.n)),
            kind="none",
            diagnostics=diagnostics,
            wall_time=wall_time,
        )

    def parts(self) -> dict[str, float]:
        """The cost and its parts."""
        return {k: float(getattr(self, k)) for k in COST_KEYS}

    def summary(self) -> dict[str, Any]:
        """What ``solution.json`` holds."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "method": self.method,
            "success": bool(self.success),
            "status": int(self.status),
            "message": self.message,
        }
        out.update(self.parts())
        out["verification"] = _jsonable(self.verification)
        out["diagnostics"] = _jsonable(self.diagnostics)
        out["wall_time"] = float(self.wall_time)
        return out

    def save(self, run_dir: str | os.PathLike, scenario_toml: str | None = None) -> FilePath:
        """Write the run directory atomically; returns its absolute path.

        An existing run directory (or empty directory) of that name is
        replaced as a whole (:func:`fieldwatch.rundir.write_run_dir`).

        Raises
        ------
        InputError
            ``run_dir`` is a file, or a directory holding other things than a run.
        """

        def fill(tmp: FilePath) -> None:
            (tmp / "solution.json").write_text(
                json.dumps(self.summary(), indent=2) + "\n", encoding="utf-8"
            )
            self._write_csv(tmp / "trajectory.csv")
            arrays = {k: getattr(self, k) for k in ARRAY_NAMES if getattr(self, k) is not None}
            np.savez_compressed(tmp / "solution.npz", **arrays)
            if scenario_toml is not None:
                (tmp / "scenario.toml").write_text(scenario_toml, encoding="utf-8")

        return write_run_dir(run_dir, fill)

    @property
    def robots(self) -> int:
        """Number of robots: 1, or m for a team (``p`` of shape (N, m, 2))."""
        return int(self.p.shape[1]) if self.p.ndim == 3 else 1

    def _write_csv(self, path: FilePath) -> None:
        m = self.robots
        if m > 1:  # t, x1, y1, …, ux1, uy1, …: each robot's columns side by side
            N = self.t.size
            data = np.column_stack(
                [self.t, self.p.reshape(N, 2 * m), self.u.reshape(N, 2 * m), self.trace_MSigma]
            )
            header = ",".join(["t", *team_columns(m), "trace_MSigma"])
            np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")
            return
        data = np.column_stack([self.t, self.p, self.u, self.trace_MSigma])
        np.savetxt(
            path, data, delimiter=",", header="t,x,y,ux,uy,trace_MSigma", comments="", fmt="%.17g"
        )


def team_columns(m: int) -> list[str]:
    """A team's ``trajectory.csv`` columns after ``t``: ``x1,y1,…,xm,ym,ux1,uy1,…,uxm,uym``."""
    pos = [f"{c}{j}" for j in range(1, m + 1) for c in ("x", "y")]
    vel = [f"{c}{j}" for j in range(1, m + 1) for c in ("ux", "uy")]
    return pos + vel


def load_solution(run_dir: str | os.PathLike) -> Solution:
    """Read a run directory written by :meth:`Solution.save`.

    Raises
    ------
    InputError
        The directory or one of its files is missing, truncated or malformed.
    """
    d = FilePath(run_dir)
    where = f"run directory {str(d)!r}"
    try:
        summary = json.loads((d / "solution.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{where}: missing solution.json", param="run_dir") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise InputError(f"{where}: solution.json is unreadable: {exc}", param="run_dir") from None
    try:
        with np.load(d / "solution.npz") as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise InputError(f"{where}: missing solution.npz", param="run_dir") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        # np.load takes a file that is not a zip for a pickle, and suggests allow_pickle:
        # loading it so would run whatever it holds
        why = "not a NumPy .npz archive" if "allow_pickle" in str(exc) else str(exc)
        raise InputError(
            f"{where}: solution.npz is unreadable (truncated or corrupt?): {why}",
            param="run_dir",
        ) from None
    if not isinstance(summary, dict):
        raise InputError(f"{where}: solution.json is not a JSON object", param="run_dir")
    bad = [k for k in ARRAY_NAMES if k in arrays and arrays[k].dtype.kind not in "biuf"]
    if bad:
        raise InputError(f"{where}: solution.npz: {bad[0]} is not numeric", param="run_dir")
    try:
        return Solution(
            scenario=str(summary["scenario"]),
            method=str(summary["method"]),
            success=bool(summary["success"]),
            status=int(summary["status"]),
            message=str(summary["message"]),
            cost=float(summary["cost"]),
            control_cost=float(summary["control_cost"]),
            estimation_cost=float(summary["estimation_cost"]),
            terminal_cost=float(summary["terminal_cost"]),
            verification=dict(summary.get("verification", {})),
            diagnostics=dict(summary.get("diagnostics", {})),
            wall_time=float(summary.get("wall_time", 0.0)),
            **{k: arrays.get(k) for k in ARRAY_NAMES},
        )
    except KeyError as exc:
        raise InputError(f"{where}: solution.json lacks {exc}", param="run_dir") from None
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{where}: solution.json has a bad value: {exc}", param="run_dir"
        ) from None


def _jsonable(obj: Any) -> Any:
    """Plain JSON types from NumPy scalars/arrays inside dicts and lists."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else str(v)
    return obj
