"""Performance harness: per-phase timings, scaling in N, the lifted baseline (docs/performance.md).

``ilc-opt bench [--quick] [--json FILE]`` (or :func:`run_bench`) times every phase of a
trial of the default study — the closed-loop quadrotor (Hummingbird, euler model, LQR about
hover with the heading frame) flying a power-line inspection task (two insulator holds,
a junction, a conductor span in a 0.1 m tube, docking at rest) — at several horizons N
with a fixed sample time ``dt = 0.02`` s. The task's times are stretched to ``T = N dt``;
for ``T`` shorter than the 36 s of the study the geometry shrinks with the square of the
time scale, so the nominal accelerations stay those of the 36 s task. The study's problem
file ships with the package (:data:`PROBLEM_FILE`, read with :mod:`importlib.resources`;
the repository's ``problems/opl_inspection.py`` links to it), so the bench runs the same
case from a clone and from an installed wheel.

Phases (the median and minimum wall-clock seconds over the repeats are recorded):

``simulate``
    closed-loop :meth:`~ilc_opt.core.model.Model.simulate` of one trial (the "plant": the same
    model with mass +10 %, inertia +15 %, thrust -5 % and a steady wind);
``linearize``
    :meth:`~ilc_opt.core.model.Model.linearize` along the measured trial;
``noilc_riccati`` / ``p2p_noilc_riccati``
    :func:`~ilc_opt.laws.riccati.noilc_riccati` with full tracking weights (the nominal
    outputs as a full reference) / with the task's point-to-point mask (by default the
    compiled C sweep from N = 1000 on, as simulate and linearise are compiled);
``qp_setup``
    first update of a fresh constrained law: sparsity pattern, first fill, the backend's
    setup (for the Riccati interior points: the stage layout) and first solve (median of
    :data:`SETUP_REPEATS` fresh laws on the same trial; the first solve's and the backend
    setup's share are printed beside it);
``qp_refill``, ``qp_update``, ``qp_solve``
    later trials: :meth:`~ilc_opt.qp.builder.NormOptimalQP.fill` with the new LTV, error
    and input; the backend's ``update`` (Riccati interior points: refill of the stage
    buffers; OSQP: numeric refactorisation); the solve of the constrained point-to-point NOILC
    (rotor-speed limits on the total input at every sample, the cable tube, docking at
    rest) by the law's default solver (``solver="auto"``) and tolerances;
``constrained_update``
    :meth:`~ilc_opt.laws.constrained.ConstrainedNormOptimal.update` as a whole (refill +
    update + solve + bookkeeping);
``trial_cycle``
    simulate + linearise + constrained update of one trial;
``lifted_noilc``
    :func:`~ilc_opt.laws.lifted.noilc_lifted`, the dense closed form with the same full
    tracking weights as ``noilc_riccati``, for ``N <= 1600`` only (O(N^2) memory, O(N^3)
    time), including the construction of the dense G. Timed with one BLAS thread:
    multithreaded OpenBLAS factorisations busy-wait and ran 5-20x slower on the shared
    2-core machine (on an idle machine two threads are ~1.7x faster than one).

Backends side by side: at every N the QP of the last timed trial is solved afresh by
every installed backend (setup + solve, the law's tolerances): iterations, seconds,
objective, largest violation and whether the KKT test accepted it; ``riccati_ipm`` both
as the law runs it (guess first) and as the interior point alone (``riccati_ipm/ipm``).

At N = 2000 and 8000 the bench QP's inequality rows do not bind at its optima (only the
docking equalities carry multipliers), so from the first update on ``riccati_ipm`` solves
it on the guessed active set (``paths`` of ``qp_solve``); at N = 500 (the geometry shrunk
fourfold) rows bind and the interior point solves most updates, as in the binding
studies of docs/performance.md.

Limits: each phase's time is also shown as a ratio to a limit estimate, its operation
count divided by a rate measured at start (:func:`machine_rates`: dense ``matmul`` flop
rate and ``copyto`` memory bandwidth). Counts (per trial, ``n = nx + nu``):

* ``simulate``, ``linearize``: ``N`` times the scalar instruction count of the CasADi step
  / linearisation function (``Function.n_instructions``);
* ``noilc_riccati``: ``N (4 nx^3 + 6 nx^2 nu + 2 nx nu^2 + nu^3/3 + 2 ny nx^2)`` flops (the
  backward sweep's matrix products and factorisation);
* ``qp_solve``: Riccati factorisations (:func:`factorisations`: one on the guessed
  active set, one per interior-point iteration) times ``N (n^3/3 + 2 n^2 nx + 2 ng n^2)``
  flops (``ng`` rows per stage; the substitutions are not counted);
* ``qp_setup``, ``qp_refill``, ``qp_update``: the bytes of the QP's matrices (16 B per
  stored entry of P and A: value and index) moved once;
* ``constrained_update`` and ``trial_cycle``: the sums of their phases' limits.

These are lower bounds (a ratio of 10 means ten times slower than the flop or byte
limit), not predictions: CasADi's scalar code and the Riccati recursions do not run at
the ``matmul`` rate.

Memory: ``peak_mb`` is the :mod:`tracemalloc` peak of one untimed run of the phase (NumPy
and Python allocations; CasADi's and OSQP's C/C++ allocations are not seen), and
``rss_delta_mb`` the growth of the process's peak resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``) over that run — 0 when the phase stays
below an earlier peak, which is why the lifted baseline runs last. Timed runs are made with
tracemalloc off (it slows Python-level loops several-fold). For ``qp_setup`` the memory is
that of a discarded law's first update, for the other ``qp_*`` phases that of the first
update trial; OSQP's own workspace shows only in the RSS growth of ``qp_setup``. The lifted
baseline is not traced at all (tracemalloc slows its Python loop building G eight-fold and
the N = 1600 run takes a minute): its ``peak_mb`` is None and ``rss_delta_mb`` is the
peak-RSS growth over its first run (it runs last, in increasing N, so this is its own).

The scaling exponent of a phase is the least-squares slope of ``log t`` against ``log N``
over the sizes at which it was measured.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from importlib import metadata
from importlib.resources import as_file, files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, cast

import numpy as np

from .._json import json_text
from ..core.constraints import ConstraintGroup
from ..core.model import Model, Trajectory
from ..core.plants import SimulatedPlant
from ..core.reference import Reference
from ..core.weights import expand_weight, masked_output_weight
from ..errors import ProblemFileError
from ..io._atomic import atomic_write_text, check_output_file
from ..laws.constrained import ConstrainedNormOptimal
from ..laws.lifted import noilc_lifted
from ..laws.riccati import noilc_riccati
from ..problems.problem import Problem, build_problem
from ..qp import NormOptimalQP, QPSolver, SolveRecord, available_solvers
from ..qp.backends import RiccatiIpmBackend

__all__ = [
    "BenchCase",
    "DT",
    "FULL_SIZES",
    "LIFTED_EXTRA",
    "LIFTED_MAX_N",
    "QUICK_SIZES",
    "TARGETS",
    "UNTARGETED",
    "SETUP_REPEATS",
    "bench_case",
    "bench_problem",
    "PROBLEM_FILE",
    "compare_backends",
    "factorisations",
    "evaluate_targets",
    "fit_exponents",
    "format_backends",
    "format_table",
    "machine_info",
    "machine_rates",
    "phase_counts",
    "run_bench",
]

DT = 0.02
FULL_SIZES: tuple[int, ...] = (500, 2000, 8000)
QUICK_SIZES: tuple[int, ...] = (200, 800)
#: extra size of the full run at which only the Riccati and lifted NOILC are timed
LIFTED_EXTRA = 1600
LIFTED_MAX_N = 1600
CASE = "quad_lqr_inspection"

#: (phase, N or None for "every N", limit in seconds or max exponent, description)
TARGETS: tuple[tuple[str, str, int | None, float], ...] = (
    ("simulate", "seconds", 8000, 0.003),
    ("linearize", "seconds", 8000, 0.010),
    ("noilc_riccati", "seconds", 8000, 0.030),
    ("qp_setup", "seconds", 8000, 0.30),
    ("constrained_update", "seconds", 8000, 0.35),
    ("trial_cycle", "seconds", 8000, 0.5),
    ("trial_cycle", "seconds", 2000, 0.12),
)
MAX_EXPONENT = 1.15
#: phases without an exponent target: the O(N^3) baseline
UNTARGETED = ("lifted_noilc",)
#: fresh constrained laws whose first update (``qp_setup``) is timed
SETUP_REPEATS = 3
MIN_SPEEDUP = 100.0

#: the study the bench times: package data of :mod:`ilc_opt.commands` (in a clone,
#: ``problems/opl_inspection.py`` is a link to it)
PROBLEM_FILE: Traversable = files(__package__) / "bench_problems" / "opl_inspection.py"
_T_NOMINAL = 36.0  # horizon of the study at time_scale = 1 [s]


def bench_problem(N: int, dt: float = DT, problem_file: str | Path | None = None) -> Problem:
    """The default inspection study (``problem_file``, default :data:`PROBLEM_FILE`, with
    its default settings) stretched to ``N`` samples: ``time_scale = N dt / 36`` and, for
    horizons shorter than the study's, ``space_scale = time_scale**2`` (the geometry
    shrinks about the start so the nominal accelerations stay those of the study)."""
    s = N * dt / _T_NOMINAL
    with ExitStack() as stack:
        path = (Path(problem_file) if problem_file is not None
                else stack.enter_context(as_file(PROBLEM_FILE)))
        if not path.is_file():
            raise ProblemFileError(f"bench: problem file {str(path)!r} does not exist")
        problem = build_problem(path, dt=dt, law="constrained", time_scale=s,
                                space_scale=min(1.0, s) ** 2)
    if problem.reference.N != N:  # pragma: no cover - T = N dt always rounds back to N
        raise RuntimeError(f"bench task compiled to N = {problem.reference.N}, expected {N}")
    return problem


@dataclass
class BenchCase:
    """Everything one horizon needs: model, "plant" parameters, task, weights, law."""

    N: int
    model: Model
    x0: np.ndarray
    exog: dict[str, np.ndarray]
    plant_exog: dict[str, Any]
    plant_params: dict[str, float]
    reference: Reference
    full_reference: Reference
    groups: list[ConstraintGroup]
    Q: np.ndarray
    R: float

    def law(self) -> ConstrainedNormOptimal:
        """A fresh constrained point-to-point NOILC law (default tolerances)."""
        return ConstrainedNormOptimal(Q=self.Q, R=self.R, constraints=self.groups)

    def plant(self, u: np.ndarray) -> Trajectory:
        """One "measured" trial: the model with mismatched parameters and wind."""
        return self.model.simulate(self.x0, u, w=self.plant_exog, p=self.plant_params)

    def model_traj(self, meas: Trajectory) -> Trajectory:
        """The measured trial as seen by the model (nominal parameters and exog)."""
        return replace(meas, w=self.model.exog(self.exog, self.N), p=self.model.params())


def bench_case(N: int, dt: float = DT) -> BenchCase:
    """Build the benchmark problem for horizon ``N`` (see the module docstring): the model,
    constraint groups, weights and mismatch of the default study (:func:`bench_problem`);
    the "plant" is the model with the mismatched parameters and the steady wind (no noise,
    gusts or saturation, so every repeat sees the same trial)."""
    problem = bench_problem(N, dt)
    settings = problem.settings
    # the default study: a simulated plant, named exogenous signals, the constrained law
    # and the quadrotor domain (not imported here) with its compiled task
    plant = cast(SimulatedPlant, problem.plant)
    plant_exog = cast("Mapping[str, np.ndarray]", plant.exog)
    model_exog = cast("dict[str, np.ndarray]", problem.model_exog)
    domain: Any = problem.domain
    wind = {k: v for k, v in plant_exog.items() if k.startswith("F_wind")}
    ref = problem.reference
    return BenchCase(
        N=N, model=cast(Model, problem.model), x0=cast(np.ndarray, problem.x0),
        exog=model_exog,
        plant_exog={**model_exog, **wind}, plant_params=dict(plant.params),
        reference=ref,
        full_reference=Reference.full(domain.task.nominal_outputs, ref.labels),
        groups=list(cast(ConstrainedNormOptimal, problem.law).constraints),
        Q=np.array([settings["q_position"]] * 3 + [settings["q_yaw"]]),
        R=settings["r_input"],
    )


# ----------------------------------------------------------------- measuring
def _maxrss_mb() -> float:
    """Peak resident set size of this process so far [MB] (Linux: ru_maxrss in KiB)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


class _Memory:
    """tracemalloc peak above the start of a (possibly nested) measured region, plus the
    growth of the peak RSS; nested regions use ``reset_peak`` without losing the outer
    peak (each reset first folds the current peak into every open region)."""

    def __init__(self) -> None:
        self._open: list[list[float]] = []  # [start traced bytes, peak so far, rss0]

    def __enter__(self) -> _Memory:
        if not tracemalloc.is_tracing():
            tracemalloc.start()
        self._fold()
        tracemalloc.reset_peak()
        cur = tracemalloc.get_traced_memory()[0]
        self._open.append([cur, cur, _maxrss_mb()])
        return self

    def _fold(self) -> None:
        peak = tracemalloc.get_traced_memory()[1] if tracemalloc.is_tracing() else 0
        for reg in self._open:
            reg[1] = max(reg[1], peak)

    def __exit__(self, *exc: object) -> None:
        self._fold()
        start, peak, rss0 = self._open.pop()
        self.peak_mb = (peak - start) / 1e6
        self.rss_delta_mb = max(0.0, _maxrss_mb() - rss0)
        if not self._open:
            tracemalloc.stop()


def _stats(times: Sequence[float]) -> tuple[float, float]:
    return float(np.median(times)), float(np.min(times))


def _record(phase: str, N: int, times: Sequence[float], peak_mb: float, rss_mb: float,
            **info: Any) -> dict[str, Any]:
    med, mn = _stats(times)
    rec = {"case": CASE, "N": int(N), "phase": phase, "seconds_median": med,
           "seconds_min": mn, "repeats": len(times), "peak_mb": round(peak_mb, 3),
           "rss_delta_mb": round(rss_mb, 1)}
    if info:
        rec["info"] = info
    return rec


#: a fast phase is repeated (beyond ``repeats``) until its timed runs span this many seconds,
#: at most :data:`MAX_REPEATS` times: 7 runs of a 3 ms phase span 21 ms, and a stall of a
#: shared host that long moved their median (simulate at N = 8000 once: median 5.1 ms,
#: minimum 2.9 ms over 7 runs)
MIN_SPAN = 0.25
MAX_REPEATS = 60


def _measure(phase: str, N: int, fn: Callable[[], object], repeats: int) -> dict[str, Any]:
    """One untimed run under tracemalloc (memory, warm-up), then at least ``repeats`` timed
    runs (more for fast phases, see :data:`MIN_SPAN`)."""
    mem = _Memory()
    with mem:
        fn()
    times: list[float] = []
    while len(times) < repeats or (sum(times) < MIN_SPAN and len(times) < MAX_REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return _record(phase, N, times, mem.peak_mb, mem.rss_delta_mb)


class _null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


class _Probe:
    """Wraps bound methods on an instance to time (and, while ``trace``, measure) them."""

    def __init__(self, mem: _Memory) -> None:
        self.mem = mem
        self.trace = False
        self.times: dict[str, list[float]] = {}
        self.peaks: dict[str, tuple[float, float]] = {}

    def wrap(self, obj: object, attr: str, phase: str) -> None:
        fn = getattr(obj, attr)

        def timed(*args: Any, **kwargs: Any) -> Any:
            ctx = self.mem if self.trace else _null()
            with ctx:
                t0 = time.perf_counter()
                out = fn(*args, **kwargs)
                dt = time.perf_counter() - t0
            if self.trace:
                self.peaks[phase] = (self.mem.peak_mb, self.mem.rss_delta_mb)
            else:
                self.times.setdefault(phase, []).append(dt)
            return out

        setattr(obj, attr, timed)


# ------------------------------------------------------------------ phases
def _trial_loop(case: BenchCase, timed_trials: int
                ) -> tuple[list[dict[str, Any]], NormOptimalQP]:
    """Run the constrained ILC on the case: trial 0 sets the QP up, trial 1 is traced for
    memory, then ``timed_trials`` trials are timed phase by phase. Returns the records and
    the law's QP (filled for the last trial)."""
    N = case.N
    law = case.law()
    mem = _Memory()
    u = np.zeros((N, case.model.nu))
    records: list[dict[str, Any]] = []

    def one_trial() -> tuple[float, float, float, SolveRecord]:
        nonlocal u
        t0 = time.perf_counter()
        meas = case.plant(u)
        t1 = time.perf_counter()
        ltv = case.model.linearize(case.model_traj(meas))
        t2 = time.perf_counter()
        e = case.reference.error(meas.y)
        upd = law.update(u, e, case.reference, ltv)
        t3 = time.perf_counter()
        u = upd.u_next
        return t1 - t0, t2 - t1, t3 - t2, cast(SolveRecord, upd.solve)

    # trial 0: pattern, first fill, backend setup + solve. Memory from a discarded law's first
    # update (traced); the timing from the real law's, untraced (tracemalloc slows the
    # Python-level pattern build several-fold).
    meas0 = case.plant(u)
    ltv0 = case.model.linearize(case.model_traj(meas0))
    e0 = case.reference.error(meas0.y)
    scratch = case.law()
    with mem:
        scratch.update(u, e0, case.reference, ltv0)
    setup_mem = (mem.peak_mb, mem.rss_delta_mb)
    del scratch
    # the first update of SETUP_REPEATS fresh laws on the same trial (one sample varied
    # 0.63-0.96 s between runs at N = 8000); the last law goes on learning
    t_first: list[float] = []
    solves: list[float] = []
    backend: list[float] = []
    for _ in range(SETUP_REPEATS):
        law = case.law()
        t0 = time.perf_counter()
        upd0 = law.update(u, e0, case.reference, ltv0)
        t_first.append(time.perf_counter() - t0)
        rec0 = cast(SolveRecord, upd0.solve)
        solves.append(rec0.solve_time)
        backend.append(rec0.setup_time)
    u = upd0.u_next
    records.append(_record("qp_setup", N, t_first, *setup_mem,
                           iterations=rec0.iterations, solver=rec0.solver,
                           backend_setup=float(np.median(backend)),
                           first_solve=float(np.median(solves))))
    probe = _Probe(mem)
    qp = law.qp
    if qp is None:  # pragma: no cover - update() always builds the QP
        raise RuntimeError("constrained law did not build its QP")
    probe.wrap(qp, "fill", "qp_refill")
    probe.wrap(law.solver.primary, "update", "qp_update")
    probe.wrap(law.solver.primary, "solve", "qp_solve")
    # trial 1: traced (memory of every phase of an update trial)
    probe.trace = True
    with mem:
        one_trial()
    cycle_peak = (mem.peak_mb, mem.rss_delta_mb)
    probe.trace = False
    cycles, updates, iters, solvers, paths, facts = [], [], [], [], [], []
    for _ in range(timed_trials):
        t_sim, t_lin, t_upd, rec = one_trial()
        cycles.append(t_sim + t_lin + t_upd)
        updates.append(t_upd)
        iters.append(int(rec.iterations))
        solvers.append(rec.solver)
        paths.append(str(rec.extra.get("path", "")))
        facts.append(factorisations(rec))
    for phase in ("qp_refill", "qp_update", "qp_solve"):
        times = probe.times.get(phase, [])
        if not times:  # e.g. the fallback solved every trial: no primary update/solve
            continue
        pk = probe.peaks.get(phase, (0.0, 0.0))
        info = ({"iterations": iters, "solvers": solvers, "paths": paths,
                 "factorisations": facts} if phase == "qp_solve" else {})
        records.append(_record(phase, N, times, pk[0], pk[1], **info))
    records.append(_record("constrained_update", N, updates, *cycle_peak))
    records.append(_record("trial_cycle", N, cycles, *cycle_peak))
    return records, qp


def factorisations(record: SolveRecord) -> int:
    """Riccati factorisations of a stage solver's solve (from its record's backend
    details): one per guessed active set tried (the guess and its corrections), one per
    iteration of the interior point; other solvers: their iterations."""
    extra = record.extra
    if extra.get("path") == "active_set":
        return 1 + int(extra.get("corrections", 0))
    guesses = 1 + int(extra.get("guess_corrections", 0)) if "guess_status" in extra else 0
    return int(record.iterations) + guesses


def compare_backends(qp: NormOptimalQP, names: Sequence[str] | None = None
                     ) -> list[dict[str, Any]]:
    """Solve ``qp`` afresh with every backend in ``names`` (default: all installed), one
    after the other, no fallback: setup and solve seconds, iterations, objective ``J``,
    largest violation, KKT residuals and acceptance. ``riccati_ipm`` is run twice: as the
    law runs it (its first solve tries the guess "no row active") and as the interior point
    alone (``riccati_ipm/ipm``, ``guess=False``)."""
    out = []
    runs: list[tuple[str, Any]] = []
    for name in names if names is not None else available_solvers():
        runs.append((name, name))
        if name == "riccati_ipm":
            runs.append(("riccati_ipm/ipm", RiccatiIpmBackend(guess=False)))
    for name, backend in runs:
        t0 = time.perf_counter()
        res = QPSolver(backend, fallback=False).solve(qp)
        wall = time.perf_counter() - t0
        r = res.record
        out.append({"N": qp.N, "solver": name, "status": r.status, "accepted": r.accepted,
                    "iterations": r.iterations, "setup_s": r.setup_time,
                    "solve_s": r.solve_time, "total_s": wall,
                    "objective": qp.objective(res.x) if res.x is not None else None,
                    "max_violation": r.max_violation, "dual_res": r.dual_res,
                    "compl_res": r.compl_res})
    return out


def machine_rates(seconds: float = 0.5) -> dict[str, float]:
    """Measured rates: ``flops_per_s`` of a dense 256 x 256 ``matmul`` on one BLAS thread
    (the phases run on one core: HPIPM, the NumPy loops) and ``bytes_per_s`` of
    ``np.copyto`` on 32 MB arrays (read + write), best of repeats within about
    ``seconds`` each and of at least 5 (the best, not the median, so that other jobs on a
    shared machine lower the rate as little as possible; a stall of the host longer than
    the window once left a single copy, and a rate 300x too low)."""
    n = 256
    a, b = np.random.default_rng(0).standard_normal((2, n, n))
    c = np.empty((n, n))
    best = np.inf
    with _blas_threads(1):
        t_end, reps = time.perf_counter() + seconds, 0
        while time.perf_counter() < t_end or reps < 5:
            t0 = time.perf_counter()
            for _ in range(4):
                np.matmul(a, b, out=c)
            best = min(best, (time.perf_counter() - t0) / 4)
            reps += 1
    flops = 2.0 * n**3 / best
    x = np.ones(4 * 1024**2)
    y = np.empty_like(x)
    best = np.inf
    t_end, reps = time.perf_counter() + seconds, 0
    while time.perf_counter() < t_end or reps < 5:
        t0 = time.perf_counter()
        np.copyto(y, x)
        best = min(best, time.perf_counter() - t0)
        reps += 1
    return {"flops_per_s": flops, "bytes_per_s": 2.0 * x.nbytes / best}


def phase_counts(case: BenchCase, qp: NormOptimalQP, factors: float
                 ) -> dict[str, tuple[str, float]]:
    """Operation count of each phase at the case's N: ``(kind, count)`` with kind
    ``'flops'`` or ``'bytes'`` (see the module docstring)."""
    N, m = case.N, case.model
    nx, nu, ny = m.nx, m.nu, m.ny
    n = nx + nu
    ng = (qp.m - N * nx) / N
    step = m.step_function()
    lin = m.linearization_function()
    ric = N * (4 * nx**3 + 6 * nx**2 * nu + 2 * nx * nu**2 + nu**3 / 3 + 2 * ny * nx**2)
    qp_bytes = 16.0 * (qp.A.nnz + qp.P.nnz)
    return {
        "simulate": ("flops", float(N * step.n_instructions())),
        "linearize": ("flops", float(N * lin.n_instructions())),
        "noilc_riccati": ("flops", float(ric)),
        "p2p_noilc_riccati": ("flops", float(ric)),
        "qp_setup": ("bytes", qp_bytes),
        "qp_refill": ("bytes", qp_bytes),
        "qp_update": ("bytes", qp_bytes),
        "qp_solve": ("flops", float(factors * N * (n**3 / 3 + 2 * n**2 * nx
                                                   + 2 * ng * n**2))),
    }


def add_limits(records: list[dict[str, Any]], counts: dict[str, tuple[str, float]],
               rates: dict[str, float], N: int) -> None:
    """Set ``limit_s`` (count / rate) and ``ratio`` (median / limit) on the records of N;
    composite phases get the sums of their parts' limits."""
    lim = {p: c / rates["flops_per_s" if k == "flops" else "bytes_per_s"]
           for p, (k, c) in counts.items()}
    if all(p in lim for p in ("qp_refill", "qp_update", "qp_solve")):
        lim["constrained_update"] = lim["qp_refill"] + lim["qp_update"] + lim["qp_solve"]
        lim["trial_cycle"] = lim["simulate"] + lim["linearize"] + lim["constrained_update"]
    for r in records:
        if r["N"] == N and r["phase"] in lim:
            r["limit_s"] = lim[r["phase"]]
            r["ratio"] = r["seconds_median"] / lim[r["phase"]]


def _phases(case: BenchCase, repeats: int, qp_trials: int,
            only: Sequence[str] | None = None, rates: dict[str, float] | None = None,
            compare: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    N, model = case.N, case.model
    u0 = np.zeros((N, model.nu))
    meas = case.plant(u0)
    traj = case.model_traj(meas)
    ltv = model.linearize(traj)
    ny, nu = model.ny, model.nu
    Qfull = expand_weight("Q", case.Q, N, ny)
    Qp2p = masked_output_weight(Qfull, case.reference.mask)
    R = expand_weight("R", case.R, N, nu)
    e_full = case.full_reference.error(meas.y)
    e_p2p = case.reference.error(meas.y)
    want = set(only) if only is not None else None
    recs: list[dict[str, Any]] = []

    def go(phase: str, fn: Callable[[], object]) -> None:
        if want is None or phase in want:
            recs.append(_measure(phase, N, fn, repeats))

    go("simulate", lambda: case.plant(u0))
    go("linearize", lambda: model.linearize(traj))
    go("noilc_riccati", lambda: noilc_riccati(ltv, e_full, u0, Qfull, R))
    go("p2p_noilc_riccati", lambda: noilc_riccati(ltv, e_p2p, u0, Qp2p, R))
    backends: list[dict[str, Any]] = []
    if want is None or "trial_cycle" in want:
        loop, qp = _trial_loop(case, qp_trials)
        recs += loop
        if rates is not None:
            fac = [r["info"]["factorisations"] for r in loop if r["phase"] == "qp_solve"]
            add_limits(recs, phase_counts(case, qp, float(np.median(fac[0]) if fac else 0)),
                       rates, N)
        if compare:
            backends = compare_backends(qp)
    return recs, backends


def _lifted(case: BenchCase, repeats: int) -> dict[str, Any]:
    """Time the dense closed form (untraced: tracemalloc slows its Python loop building G
    eight-fold); memory is the peak-RSS growth over the first run only (``peak_mb`` None)."""
    N, model = case.N, case.model
    u0 = np.zeros((N, model.nu))
    meas = case.plant(u0)
    ltv = model.linearize(case.model_traj(meas))
    Qfull = expand_weight("Q", case.Q, N, model.ny)
    R = expand_weight("R", case.R, N, model.nu)
    e_full = case.full_reference.error(meas.y)
    times = []
    rss = 0.0
    with _blas_threads(1) as blas:
        for i in range(repeats):
            rss0 = _maxrss_mb()
            t0 = time.perf_counter()
            noilc_lifted(ltv, e_full, u0, Qfull, R, max_size=1_000_000)
            times.append(time.perf_counter() - t0)
            if i == 0:
                rss = max(0.0, _maxrss_mb() - rss0)
    rec = _record("lifted_noilc", N, times, 0.0, rss,
                  blas_threads=1 if blas.found else "default")
    rec["peak_mb"] = None
    return rec


# ------------------------------------------------------------------ summary
def fit_exponents(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Least-squares slope of ``log seconds_median`` against ``log N`` for every phase
    measured at two or more sizes."""
    out: dict[str, float] = {}
    for phase in dict.fromkeys(r["phase"] for r in records):
        pts = sorted({r["N"]: r["seconds_median"] for r in records
                      if r["phase"] == phase and r["seconds_median"] > 0}.items())
        if len(pts) >= 2:
            x = np.log([p[0] for p in pts])
            y = np.log([p[1] for p in pts])
            out[phase] = float(np.polyfit(x, y, 1)[0])
    return out


def _lookup(records: Sequence[dict[str, Any]], phase: str, N: int | None) -> float | None:
    for r in records:
        if r["phase"] == phase and r["N"] == N:
            return float(r["seconds_median"])
    return None


def evaluate_targets(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The performance targets of the issue, each with its value and ``met`` (None when
    the size it refers to was not measured)."""
    out: list[dict[str, Any]] = []
    for phase, _kind, N, limit in TARGETS:
        v = _lookup(records, phase, N)
        out.append({"target": f"{phase} median at N={N} <= {limit:g} s", "value": v,
                    "limit": limit, "met": None if v is None else bool(v <= limit)})
    exps = fit_exponents(records)
    for phase, k in exps.items():
        if phase in UNTARGETED:
            continue
        out.append({"target": f"{phase} scaling exponent <= {MAX_EXPONENT}", "value": k,
                    "limit": MAX_EXPONENT, "met": bool(k <= MAX_EXPONENT)})
    lifted = [r["N"] for r in records if r["phase"] == "lifted_noilc"]
    both = [n for n in lifted if _lookup(records, "noilc_riccati", n)]
    if both:
        n = max(both)
        ratio = (cast(float, _lookup(records, "lifted_noilc", n))
                 / cast(float, _lookup(records, "noilc_riccati", n)))
        out.append({"target": f"lifted / Riccati at N={n} >= {MIN_SPEEDUP:g}x "
                              f"(the target is stated at N={LIFTED_MAX_N})",
                    "value": ratio, "limit": MIN_SPEEDUP,
                    "met": bool(ratio >= MIN_SPEEDUP) if n == LIFTED_MAX_N else None})
    return out


def _fmt_s(t: float | None) -> str:
    if t is None:
        return "-"
    if t < 1.0:
        return f"{t * 1e3:.1f} ms"
    return f"{t:.2f} s"


PHASE_ORDER = ("simulate", "linearize", "noilc_riccati", "p2p_noilc_riccati", "qp_setup",
               "qp_refill", "qp_update", "qp_solve", "constrained_update", "trial_cycle",
               "lifted_noilc")


def format_table(records: Sequence[dict[str, Any]]) -> str:
    """Readable tables: median [min] per phase and N with the fitted exponent, the peak
    memory, and the targets."""
    Ns = sorted({r["N"] for r in records})
    phases = [p for p in PHASE_ORDER if any(r["phase"] == p for r in records)]
    phases += [p for p in dict.fromkeys(r["phase"] for r in records) if p not in phases]
    exps = fit_exponents(records)
    by = {(r["phase"], r["N"]): r for r in records}
    w = 24
    lines = ["seconds: median [min] over the repeats (n = repeats); k = fitted exponent in N",
             f"{'phase':<19}" + "".join(f"{'N=' + str(n):>{w}}" for n in Ns) + f"{'k':>7}"]
    for p in phases:
        cells = []
        for n in Ns:
            r = by.get((p, n))
            cells.append("-" if r is None else
                         f"{_fmt_s(r['seconds_median'])} [{_fmt_s(r['seconds_min'])}]"
                         f" n{r['repeats']}")
        k = f"{exps[p]:.2f}" if p in exps else "-"
        lines.append(f"{p:<19}" + "".join(f"{c:>{w}}" for c in cells) + f"{k:>7}")
    lines += ["", "memory: tracemalloc peak MB / peak-RSS growth MB",
              f"{'phase':<19}" + "".join(f"{'N=' + str(n):>{w}}" for n in Ns)]
    for p in phases:
        cells = []
        for n in Ns:
            r = by.get((p, n))
            pk = "-" if r is None or r["peak_mb"] is None else f"{r['peak_mb']:.1f}"
            cells.append("-" if r is None else f"{pk} / {r['rss_delta_mb']:.0f}")
        lines.append(f"{p:<19}" + "".join(f"{c:>{w}}" for c in cells))
    if any("ratio" in r for r in records):
        lines += ["", "ratio of the median to the limit estimate (count / measured rate)",
                  f"{'phase':<19}" + "".join(f"{'N=' + str(n):>{w}}" for n in Ns)]
        for p in phases:
            if not any("ratio" in r for r in records if r["phase"] == p):
                continue
            cells = []
            for n in Ns:
                r = by.get((p, n))
                cells.append("-" if r is None or "ratio" not in r else
                             f"{r['ratio']:.0f}x of {_fmt_s(r['limit_s'])}")
            lines.append(f"{p:<19}" + "".join(f"{c:>{w}}" for c in cells))
    its = [(r["N"], r["info"]["iterations"]) for r in records
           if r["phase"] == "qp_solve" and "info" in r]
    if its:
        lines += ["", "QP iterations per timed trial: "
                  + "; ".join(f"N={n}: {v}" for n, v in its)]
    first = [(r["N"], r["info"]) for r in records
             if r["phase"] == "qp_setup" and "first_solve" in r.get("info", {})]
    if first:
        lines += ["", "qp_setup, of which first solve / backend setup (medians): "
                  + "; ".join(f"N={n}: {_fmt_s(i['first_solve'])} ({i['iterations']} it) / "
                              f"{_fmt_s(i['backend_setup'])}" for n, i in first)]
    lines += ["", "targets:"]
    for t in evaluate_targets(records):
        v = t["value"]
        val = "-" if v is None else (f"{v:.3g}" if "exponent" in t["target"] or "x " in
                                     t["target"] else _fmt_s(v))
        mark = {True: "met", False: "MISSED", None: "n/a"}[t["met"]]
        lines.append(f"  [{mark:>6}] {t['target']}: {val}")
    return "\n".join(lines)


def format_backends(rows: Sequence[dict[str, Any]]) -> str:
    """The side-by-side table of :func:`compare_backends` results."""
    lines = ["backends on the same QP (fresh setup + solve, no fallback; J = objective, "
             "viol = largest row violation, acc = KKT test passed)",
             f"{'N':>6} {'solver':<15} {'status':<22} {'it':>5} {'setup':>10} {'solve':>10}"
             f" {'J':>22} {'viol':>9} {'dual':>9} {'acc':>4}"]
    for r in rows:
        J = "-" if r["objective"] is None else f"{r['objective']:.15g}"
        lines.append(f"{r['N']:>6} {r['solver']:<15} {str(r['status'])[:22]:<22} "
                     f"{r['iterations']:>5} {_fmt_s(r['setup_s']):>10} "
                     f"{_fmt_s(r['solve_s']):>10} {J:>22} {r['max_violation']:>9.1e} "
                     f"{r['dual_res']:>9.1e} {'yes' if r['accepted'] else 'no':>4}")
    return "\n".join(lines)


def machine_info() -> dict[str, Any]:
    """CPU, cores, memory, Python and library versions, load and the date (UTC)."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gb = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal"):
                    mem_gb = round(int(line.split()[1]) / 1024**2, 1)
                    break
    except OSError:
        pass
    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()

    def ver(pkg: str) -> str | None:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu": cpu, "cores": os.cpu_count(), "usable_cores": usable, "memory_gb": mem_gb,
        "platform": platform.platform(), "python": platform.python_version(),
        "numpy": ver("numpy"), "scipy": ver("scipy"), "casadi": ver("casadi"),
        "osqp": ver("osqp"), "clarabel": ver("clarabel"), "piqp": ver("piqp"),
        "loadavg_start": load,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


# --------------------------------------------------------------------- entry
def run_bench(
    quick: bool = False,
    json_path: str | None = None,
    *,
    sizes: Sequence[int] | None = None,
    lifted_sizes: Sequence[int] | None = None,
    repeats: int | None = None,
    qp_trials: int | None = None,
    verbose: bool = True,
    compare: bool = True,
) -> list[dict[str, Any]]:
    """Run the benchmark, print the tables and optionally write JSON.

    Parameters
    ----------
    quick : bool
        Sizes :data:`QUICK_SIZES` and fewer repeats (well under a minute).
    json_path : str, optional
        Write ``{"machine", "settings", "records", "exponents", "targets"}`` there.
    sizes, lifted_sizes : sequences of int, optional
        Override the horizons of all phases / of the lifted baseline (default: the sizes
        ``<= 1600`` plus, in full mode, :data:`LIFTED_EXTRA`, where the Riccati NOILC is
        timed too for the comparison).
    repeats, qp_trials : int, optional
        Timed repeats of the fast phases / timed ILC trials of the QP phases.
    verbose : bool
        Print progress and the tables.
    compare : bool
        Solve each N's QP with every installed backend side by side.

    Returns
    -------
    list of dict
        The records (see the module docstring).
    """
    if json_path is not None:  # refused before the bench, not after it
        check_output_file(json_path, "--json")
    sizes = tuple(sizes if sizes is not None else (QUICK_SIZES if quick else FULL_SIZES))
    if lifted_sizes is None:
        lifted_sizes = tuple(n for n in sizes if n <= LIFTED_MAX_N)
        if not quick and LIFTED_EXTRA not in lifted_sizes:
            lifted_sizes = (*lifted_sizes, LIFTED_EXTRA)
    lifted_sizes = tuple(sorted(lifted_sizes))
    repeats = int(repeats if repeats is not None else (3 if quick else 7))
    qp_trials = int(qp_trials if qp_trials is not None else (2 if quick else 5))
    say = print if verbose else (lambda *a, **k: None)
    machine = machine_info()
    say(f"ilc-opt bench ({'quick' if quick else 'full'}): {CASE}, dt = {DT} s, "
        f"N in {list(sizes)}, lifted at {list(lifted_sizes)}; {machine['cpu']}, "
        f"{machine['usable_cores']} cores, load {machine['loadavg_start']}")
    t_start = time.perf_counter()
    # warm-up (discarded): imports, first CasADi/QP solver calls, page faults of the allocator
    _phases(bench_case(min(sizes)), 1, 1)
    rates = machine_rates()
    machine["rates"] = rates
    say(f"  machine rates: {rates['flops_per_s'] / 1e9:.1f} Gflop/s (matmul), "
        f"{rates['bytes_per_s'] / 1e9:.1f} GB/s (copy)")
    records: list[dict[str, Any]] = []
    backends: list[dict[str, Any]] = []
    cases: dict[int, BenchCase] = {}
    for N in sorted(set(sizes) | set(lifted_sizes)):
        cases[N] = bench_case(N)
        if N in sizes:
            say(f"  N = {N}: all phases ...", flush=True)
            recs, bk = _phases(cases[N], repeats, qp_trials, rates=rates,
                               compare=compare)
            records += recs
            backends += bk
        elif N in lifted_sizes:  # the comparison point: Riccati only
            say(f"  N = {N}: Riccati NOILC ...", flush=True)
            records += _phases(cases[N], repeats, qp_trials, only=("noilc_riccati",))[0]
    # the lifted baseline last: its O(N^2) memory would mask the RSS growth of the rest
    for N in lifted_sizes:
        say(f"  N = {N}: lifted NOILC ...", flush=True)
        reps = 1 if N > 800 else (1 if quick else 3)
        records.append(_lifted(cases[N], reps))
    elapsed = time.perf_counter() - t_start
    machine["loadavg_end"] = [round(x, 2) for x in os.getloadavg()] if hasattr(
        os, "getloadavg") else None
    machine["bench_seconds"] = round(elapsed, 1)
    exps = fit_exponents(records)
    targets = evaluate_targets(records)
    say("")
    say(format_table(records))
    if backends:
        say("")
        say(format_backends(backends))
    say(f"\nmachine: {json_text(machine)}")
    if json_path is not None:
        doc: dict[str, Any]
        doc = {"machine": machine,
               "settings": {"quick": bool(quick), "dt": DT, "sizes": list(sizes),
                            "lifted_sizes": list(lifted_sizes), "repeats": repeats,
                            "qp_trials": qp_trials},
               "records": records, "exponents": exps, "targets": targets,
               "backends": backends}
        doc["settings"]["compare"] = bool(compare)
        atomic_write_text(Path(json_path), json_text(doc, indent=1))
        say(f"wrote {json_path}")
    return records


class _blas_threads:
    """Limit the threads of every loaded OpenBLAS (NumPy's and SciPy's) inside the block.

    Multithreaded OpenBLAS factorisations (``?sytrf``, ``?potrf``) busy-wait and are up to
    20x *slower* than one thread on a loaded 2-core machine; the lifted baseline is
    timed with one thread so that it is not penalised by that. A no-op where the libraries
    or their symbols cannot be found."""

    _NAMES = ("scipy_openblas", "openblas")
    _SUFFIXES = ("64_", "")

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self._saved: list[tuple[Any, int]] = []
        self.found = False

    @classmethod
    def _libs(cls) -> list[tuple[Any, Any]]:
        import ctypes

        try:
            with open("/proc/self/maps") as fh:
                maps = fh.read()
        except OSError:
            return []
        paths = sorted({ln.split()[-1] for ln in maps.splitlines()
                        if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
        out = []
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for name in cls._NAMES:
                for suf in cls._SUFFIXES:
                    get = getattr(lib, f"{name}_get_num_threads{suf}", None)
                    put = getattr(lib, f"{name}_set_num_threads{suf}", None)
                    if get is not None and put is not None:
                        out.append((get, put))
                        break
                else:
                    continue
                break
        return out

    def __enter__(self) -> _blas_threads:
        for get, put in self._libs():
            self._saved.append((put, int(get())))
            put(self.n)
        self.found = bool(self._saved)
        return self

    def __exit__(self, *exc: object) -> None:
        for put, n in self._saved:
            put(n)
        self._saved.clear()
