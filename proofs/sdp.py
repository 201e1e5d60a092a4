"""Running small SDPs with cvxpy + Clarabel, and mapping what comes back to a verdict.

:func:`largest_affine_lmi` solves the one shape the gain conditions need (maximise a
parameter over affine LMIs) as a cached parametrised problem, compiled once per shape.

cvxpy reports ``optimal``, ``optimal_inaccurate``, ``infeasible``, ``infeasible_inaccurate``,
``unbounded`` and so on. Only ``optimal`` can lead to ``pass``, and only after the returned
matrices are re-checked by numpy, independently of the solver.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from qverify.proofs.status import Status

_SOLVE_SECONDS = [0.0]


def reset_solve_time() -> None:
    """Reset the accumulated solver wall time (for benchmarks and reports)."""
    _SOLVE_SECONDS[0] = 0.0


def solve_time() -> float:
    """Wall time spent in :func:`solve` since the last reset, in seconds."""
    return _SOLVE_SECONDS[0]


@dataclass(frozen=True)
class SolveOutcome:
    """The solver's status mapped to qverify's vocabulary, with its raw name."""

    status: Status
    solver_status: str
    message: str


def solve(problem: cp.Problem, solver: str = "CLARABEL") -> SolveOutcome:
    """Solve ``problem`` and classify the outcome. Never raises on solver failure."""
    import time

    started = time.perf_counter()
    # Clarabel's in-place data update of a cached solver can panic on a re-solve; a fresh
    # solver each time keeps the compiled (DPP) problem, which is where the reuse pays.
    cache = getattr(problem, "_solver_cache", None)
    if isinstance(cache, dict):
        cache.clear()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the status below carries "inaccurate"
            problem.solve(solver=solver)
    except BaseException as exc:  # noqa: B036 (a Rust panic is a BaseException)
        if type(exc).__name__ != "PanicException" and not isinstance(exc, cp.error.SolverError):
            raise
        _SOLVE_SECONDS[0] += time.perf_counter() - started
        return SolveOutcome(
            Status.INCONCLUSIVE,
            "solver_error",
            f"{solver} failed ({type(exc).__name__}: {exc}); try another solver (SCS) or "
            "rescale the gains",
        )
    _SOLVE_SECONDS[0] += time.perf_counter() - started
    raw = str(problem.status)
    if raw == cp.OPTIMAL:
        return SolveOutcome(Status.PASS, raw, f"{solver}: optimal")
    if raw in (cp.INFEASIBLE, cp.UNBOUNDED):
        return SolveOutcome(Status.FAIL, raw, f"{solver}: {raw}")
    return SolveOutcome(
        Status.INCONCLUSIVE,
        raw,
        f"{solver} returned {raw!r}; an inaccurate answer is not a proof — "
        "try tighter solver tolerances, another solver, or better-scaled gains",
    )


_AFFINE_LMI_CACHE: dict[tuple, tuple[cp.Problem, cp.Variable, list, cp.Parameter]] = {}


def _affine_lmi_problem(shape: tuple, solver: str):
    """A cached parametrised problem ``max y_0 s.t. y >= 0, C_k + Σ_i y_i A_ki ⪰ δ I``.

    cvxpy compiles a parametrised (DPP) problem once; later solves only substitute the
    parameters, which is most of an SDP's wall time for these small problems.
    """
    key = (shape, solver)
    if key not in _AFFINE_LMI_CACHE:
        sizes, count = shape
        y = cp.Variable(count)
        margin = cp.Parameter(nonneg=True)
        parameters, constraints = [], [y >= 0]
        for size in sizes:
            constant = cp.Parameter((size, size), symmetric=True)
            slopes = [cp.Parameter((size, size), symmetric=True) for _ in range(count)]
            parameters.append((constant, slopes))
            expression = constant + sum(y[i] * slopes[i] for i in range(count))
            constraints.append(expression - margin * np.eye(size) >> 0)
        problem = cp.Problem(cp.Maximize(y[0]), constraints)
        _AFFINE_LMI_CACHE[key] = (problem, y, parameters, margin)
    return _AFFINE_LMI_CACHE[key]


def largest_affine_lmi(blocks, margin: float, solver: str = "CLARABEL"):
    """Maximise ``y_0`` over ``y >= 0`` subject to ``C_k + Σ_i y_i A_ki ⪰ margin I``.

    ``blocks`` is a list of ``(C_k, [A_k0, A_k1, ...])`` (symmetric numpy matrices, the same
    number of slopes in each). Returns the :class:`SolveOutcome` and ``y`` (``None`` when the
    solver returned no point).
    """
    sizes = tuple(len(constant) for constant, _ in blocks)
    count = len(blocks[0][1])
    problem, y, parameters, margin_parameter = _affine_lmi_problem((sizes, count), solver)
    for (constant, slopes), (constant_parameter, slope_parameters) in zip(
        blocks, parameters, strict=True
    ):
        constant = np.asarray(constant, dtype=float)
        constant_parameter.value = 0.5 * (constant + constant.T)
        for slope, slope_parameter in zip(slopes, slope_parameters, strict=True):
            slope = np.asarray(slope, dtype=float)
            slope_parameter.value = 0.5 * (slope + slope.T)
    margin_parameter.value = float(margin)
    y.value = None
    outcome = solve(problem, solver)
    value = None if y.value is None else np.asarray(y.value, dtype=float).copy()
    return outcome, value
