"""What the command line prints: progress on stderr, and ``solve``'s summary and verification.

Standard library only at import (the command line's start stays light).
"""

from __future__ import annotations

import math
import re
import shutil
import sys
import time

from .parser import cli_words

#: IPOPT's per-iteration progress messages (from the direct solver)
_ITERATION = re.compile(r"\biter\s+\d+\b")

#: away from a terminal, at most one iteration line per this many seconds
ITERATION_LINE_EVERY = 5.0


class ProgressPrinter:
    """Progress on stderr, stamped with the elapsed time.

    IPOPT's iteration messages share one updating line on a terminal (each
    overwrites the last, cut to the terminal's width so that it never wraps;
    the next other message starts a new line). Away from a terminal (a log
    file), or with ``updating=False`` (when IPOPT's own log is printed too),
    they are thinned to one every ``ITERATION_LINE_EVERY`` seconds of each
    stage (the first of a stage always shows), so that a long solve's log
    stays short.
    """

    def __init__(self, quiet: bool, stream=None, updating: bool = True):
        self._clock = time.perf_counter
        self.start = self._clock()
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.updating = updating and bool(getattr(self.stream, "isatty", lambda: False)())
        self._open_line = False  # an iteration line is showing, without its newline
        self._last_iteration_line = -math.inf

    def __call__(self, message: str) -> None:
        if self.quiet:
            return
        now = self._clock() - self.start
        line = f"[{now:7.1f} s] {message}"
        if _ITERATION.search(message):
            if self.updating:
                width = shutil.get_terminal_size().columns - 1
                self.stream.write("\r" + line[:width] + "\x1b[K")
                self._open_line = True
            elif now - self._last_iteration_line >= ITERATION_LINE_EVERY:
                self.stream.write(line + "\n")
                self._last_iteration_line = now
        else:
            self.stream.write(("\n" if self._open_line else "") + line + "\n")
            self._open_line = False
            self._last_iteration_line = -math.inf  # a new stage: show its first iteration
        self.stream.flush()

    def close(self) -> None:
        """End an open iteration line (before printing a summary)."""
        if self._open_line and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
        self._open_line = False


def has_trajectory(solution) -> bool:
    """A trajectory worth writing: two samples or more, re-costed by the evaluator (finite J)."""
    t = solution.t
    return t is not None and t.size > 1 and math.isfinite(solution.cost)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def nothing_written(solution) -> str:
    """Why no run directory is written, with the solver's own cost when there is a path."""
    text = f"{cli_words(solution.message)}; nothing written"
    own = solution.verification.get("cost_solver")
    has_path = solution.t is not None and solution.t.size > 1
    if has_path and _number(own) and math.isfinite(own) and f"{own:.10g}" not in text:
        text += f" (the solver's own J = {own:.10g}, not re-costed by the evaluator)"
    return text


def verification_kind(solution) -> str:
    """The kind of check the answer's figures come from, as the method declared it.

    One of :data:`fieldwatch.methods.contract.VERIFICATION_KINDS` (``"pmp"``,
    ``"first-order"``, ``"ipopt"``, ``"evaluated"``, ``"none"``), a plug-in method's own
    kind, or ``"undeclared"`` (a run saved without one).
    """
    return str((solution.verification or {}).get("kind", "undeclared"))


#: the figures printed for each kind of verification: (key, label, format); absent keys skipped
_FIGURES = {
    "pmp": [
        ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
        ("bvp_max_rms_residual", "BVP max rms residual", "{:.2e}"),
        ("hamiltonian_relative_drift", "Hamiltonian drift", "{:.2e} relative"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
    ],
    "first-order": [
        ("gradient_relative", "projected |grad J_Δ| / |J|", "{:.2e}"),
        ("discretisation_error", "J_Δ vs evaluator J", "{:.2e} relative (discretisation)"),
        ("refinement_change", "J moved on last Δt halving", "{:.2e} relative"),
        ("steps", "time steps", "{:d}"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
        ("speed_limit_excess", "speed over u_max", "{:.2e} relative"),
        ("hull_outside_domain", "path outside the domain", "{:.2e}"),
    ],
    "ipopt": [
        ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
        ("ipopt_iterations", "IPOPT iterations", "{:d}"),
        ("hamiltonian_drift", "Hamiltonian drift", "{:.2e} relative (multipliers)"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
        ("speed_limit_excess", "speed over u_max", "{:.2e} relative"),
    ],
    "evaluated": [
        ("max_speed", "fastest speed", "{:.4g}"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
    ],
}
#: the figures of a kind not listed above (a plug-in's): these where present
_ANY_KIND = [
    ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
    ("u_tf_norm", "|u(tf)|", "{:.2e}"),
]

#: printed whatever the kind
_EVERY_KIND = [("min_eig_Sigma", "min eigenvalue of Sigma", "{:.4g}")]

#: how a failed check is named: "figures of the ... check"
_CHECK_NAMES = {"pmp": "PMP", "first-order": "first-order", "ipopt": "IPOPT",
                "evaluated": "evaluator's"}  # fmt: skip


def _figure(value, fmt: str) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "not measured (one grid only)" if math.isinf(value) else "not measured"
    return fmt.format(int(value) if fmt == "{:d}" else value)


def _point(xy) -> str:
    """``(x, y)`` to 4 digits, round-off about 0 shown as 0."""
    scale = max(abs(float(xy[0])), abs(float(xy[1])), 1.0)
    x, y = (float(c) if abs(c) > 1e-9 * scale else 0.0 for c in xy)
    return f"({x:.4g}, {y:.4g})"


def solve_summary(name: str, solution, run_dir) -> list[str]:
    """The lines ``fieldwatch solve`` prints about a written run.

    The first says what the answer is (a best-found, unverified one says so);
    the verification block says which kind of check it passed (or was put to)
    and prints the figures that kind has.
    """
    import numpy as np  # the solution's arrays are NumPy's: it is loaded already

    from ...methods.contract import Verification

    v = solution.verification or {}
    checked = Verification.of(v)
    kind = checked.kind
    head = cli_words(solution.message)
    if solution.success:
        verified = checked.description
    else:
        if "not verified" not in head:
            head = f"best found, optimality not verified: {head}"
        check = _CHECK_NAMES.get(kind, f"{kind!r}")
        verified = f"NOT verified (status {solution.status}; figures of the {check} check)"
    lines = [f"{name}: {head}"]
    for key, label in (
        ("cost", "J"),
        ("control_cost", "control"),
        ("estimation_cost", "estimation"),
        ("terminal_cost", "terminal"),
    ):
        lines.append(f"  {label:12s} = {getattr(solution, key):.10g}")
    lines.append(f"  verification: {verified}")
    for key, label, fmt in _FIGURES.get(kind, _ANY_KIND) + _EVERY_KIND:
        if _number(v.get(key)):
            lines.append(f"    {label:28s} {_figure(v[key], fmt)}")
    second = v.get("second_order")
    if isinstance(second, dict):
        from ...methods.second_order import SecondOrder

        lines.append(f"  second order: {SecondOrder.from_dict(second).line()}")
    lines.extend(periodic_lines(solution.diagnostics))
    speed = float(np.max(np.linalg.norm(solution.u, axis=-1)))
    if solution.p.ndim == 3:  # a team: where each robot ends
        ends = ", ".join(_point(q) for q in solution.p[-1])
        lines.append(f"  {solution.p.shape[1]} robots end at {ends}; fastest speed {speed:.4g}")
        if _number(v.get("least_separation")):
            lines.append(
                f"  robots at least {v['least_separation']:.6g} apart "
                f"(min_separation {v['min_separation']:g})"
            )
    else:
        lines.append(f"  ends at {_point(solution.p[-1])}; fastest speed {speed:.4g}")
    lines.extend(site_lines(v))
    lines.append(f"  wall time {solution.wall_time:.1f} s; files in {run_dir}")
    return lines


def site_lines(v: dict) -> list[str]:
    """A site's figures (methods/obstacles.check_path): the path's least clearance to the
    obstacles and its margin inside the geofence, on the spline's hulls and its resampling."""
    out = []
    if _number(v.get("least_clearance")):
        hull = v.get("hull_clearance_excess")
        proof = (f"; its spline's hulls {v['clearance'] + hull:.6g}" if _number(hull) else "")
        out.append(
            f"  nearest obstacle {v['least_clearance']:.6g} away on a "
            f"{v['clearance_resolution']:.3g} s resampling (clearance {v['clearance']:g}{proof})"
        )
    if _number(v.get("least_fence_margin")):
        out.append(
            f"  inside the geofence by at least {v['least_fence_margin']:.6g} (resampling); "
            f"{int(v.get('hulls_outside_fence', 0))} steps' hulls outside it"
        )
    return out


def _multiplier(z) -> str:
    re_, im = (float(v) for v in z)
    return f"{re_:.3g}" if abs(im) <= 1e-12 * max(abs(re_), 1e-300) else f"{re_:.3g}{im:+.3g}i"


def periodic_lines(diagnostics) -> list[str]:
    """A periodic loop's figures (``diagnostics["periodic"]``): T, ρ, Floquet, contraction."""
    per = (diagnostics or {}).get("periodic")
    if not isinstance(per, dict) or not _number(per.get("period")):
        return []
    lines = [
        f"  periodic loop: period T = {per['period']:.7g} s, average cost rho = "
        f"{per['average_cost']:.10g} (J above: one lap, rho T)"
    ]
    mu = per.get("floquet_multipliers") or []
    radius = per.get("floquet_spectral_radius")
    if mu and _number(radius):
        inside = "all inside the unit circle" if radius < 1 else "NOT all inside the unit circle"
        lines.append(
            f"    Floquet multipliers (Sigma-map over a lap): {', '.join(map(_multiplier, mu))}"
        )
        lines.append(f"      {inside} (largest |mu| = {radius:.3g}): the stabilising Sigma")
    contraction = per.get("contraction_per_lap")
    if _number(contraction):
        starts = per.get("contraction") or {}
        laps = [v.get("laps_to_1e-9") for v in starts.values() if isinstance(v, dict)]
        settled = f", settled to 1e-9 within {max(laps)} laps" if laps and None not in laps else ""
        lines.append(
            f"    Sigma contracts per lap from any Sigma0: at most {contraction:.3g} "
            f"({len(starts)} starts{settled})"
        )
    return lines


#: at most this many local optima are listed on the terminal (all are in solution.json)
OPTIMA_SHOWN = 4
#: at most this many start names per optimum
STARTS_SHOWN = 4


def optima_lines(diagnostics) -> list[str]:
    """The distinct local optima the solver met (``diagnostics["optima"]``), a few lines.

    Each entry is ``{"cost", "count", "starts", "end_position"}`` (and
    ``"measure"``, what the cost is), sorted by cost; nothing is derived when
    the solver gave none (an empty list).
    """
    optima = (diagnostics or {}).get("optima")
    if not isinstance(optima, list) or not optima:
        return []
    shown = []
    for opt in optima:
        if not isinstance(opt, dict) or not _number(opt.get("cost")):
            continue
        starts = [str(s) for s in opt.get("starts") or []]
        count = opt.get("count", len(starts))
        names = ", ".join(starts[:STARTS_SHOWN]) + (", ..." if len(starts) > STARTS_SHOWN else "")
        text = f"J = {opt['cost']:.10g} ({count} start{'' if count == 1 else 's'}"
        text += f": {names})" if names else ")"
        end = opt.get("end_position")
        if isinstance(end, (list, tuple)) and len(end) == 2 and all(map(_number, end)):
            text += f", ends at {_point(end)}"
        shown.append(text)
    if not shown:
        return []
    label = optima[0].get("measure") if isinstance(optima[0], dict) else None
    lines = [f"  local optima met: {len(shown)}" + (f" ({label})" if label else "")]
    lines += [f"    {text}" for text in shown[:OPTIMA_SHOWN]]
    if len(shown) > OPTIMA_SHOWN:
        lines.append(f"    ... and {len(shown) - OPTIMA_SHOWN} more (solution.json)")
    return lines
