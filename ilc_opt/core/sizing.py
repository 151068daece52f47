"""Memory a run will need, estimated from N and the model sizes, against what the machine has.

The estimate counts, per sample, the working set of one learning update and the trials a
run keeps in memory:

.. math::

    M \\approx 8\\,N\\,\\big(c_w\\,(n_x + n_y + n_s)(n_x + n_u)
          + K\\,(2 n_u + 2 n_y + n_x + n_s)\\big) \\;+\\; M_\\text{lifted}

bytes, where :math:`(n_x + n_y + n_s)(n_x + n_u)` is the number of entries of one sample's
Jacobians (:math:`A_t, B_t`, the output and signal rows), :math:`c_w` the number of such
copies the simulation, linearisation and update hold at once (:data:`WORK_COPIES`), and
:math:`K` trials each keep :math:`u, u_{next}, y, e, x` and the signals. A dense (lifted)
law adds :math:`M_\\text{lifted} = 8\\,(N n_y \\cdot N n_u + 2 (N n_u)^2)` for the lifted
matrix and its normal equations. :data:`WORK_COPIES` is measured, not derived: the peak
resident memory of the quadrotor inspection problem (``ilc-opt run opl_inspection``,
constrained QP, 2 trials) is 256, 350 and 631 MB at N = 1800, 3600 and 9000 (dt = 0.02,
0.01, 0.004 s): 52 kB more per sample, 20 times its 2.6 kB of Jacobians (nx = 12, nu = 4,
ny = 4, ns = 4); the mass-spring-damper example (``user_lti``) gives 10 times. The
estimate is meant to refuse runs that cannot fit, not to predict the peak closely.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ValueRangeError

__all__ = ["WORK_COPIES", "estimate_run_memory", "available_memory", "check_memory",
           "format_bytes", "estimate_result_bytes", "check_disk"]

#: bytes of a trial file besides its arrays (zip headers, the JSON of info and row)
TRIAL_FILE_OVERHEAD = 8192

#: copies of one sample's Jacobians held during an update (measured, see the module notes)
WORK_COPIES = 20


def estimate_run_memory(N: int, nx: int, nu: int, ny: int, ns: int = 0, trials: int = 1,
                        *, lifted: bool = False) -> int:
    """Estimated peak memory [bytes] of a run of ``trials`` trials of ``N`` samples."""
    N, trials = int(N), int(trials)
    stage = (nx + ny + ns) * (nx + nu)
    kept = 2 * nu + 2 * ny + nx + ns
    total = 8 * N * (WORK_COPIES * stage + trials * kept)
    if lifted:
        total += 8 * ((N * ny) * (N * nu) + 2 * (N * nu) ** 2)
    return int(total)


def estimate_result_bytes(N: int, nx: int, nu: int, ny: int, ns: int = 0,
                          trials: int = 1) -> int:
    """Estimated size [bytes] of the trial files of a run: per trial the float64 arrays
    ``u, u_next, y, e, x`` and the signals, :math:`8 N (2 n_u + 2 n_y + n_x + n_s)`, plus
    :data:`TRIAL_FILE_OVERHEAD`."""
    per_trial = 8 * int(N) * (2 * nu + 2 * ny + nx + ns) + TRIAL_FILE_OVERHEAD
    return int(trials) * per_trial


def check_disk(estimate: int, directory: str | Path, what: str,
               free: int | None = None) -> None:
    """Raise :class:`~ilc_opt.errors.ValueRangeError` if ``estimate`` bytes exceed the free
    space of the file system of ``directory`` (its nearest existing parent; ``free``
    default: :func:`shutil.disk_usage`; unknown: no check)."""
    import shutil

    if free is None:
        here = Path(directory).absolute()
        while not here.exists() and here != here.parent:
            here = here.parent
        try:
            free = shutil.disk_usage(here).free
        except OSError:
            return
    if estimate > free:
        raise ValueRangeError(
            f"{what}: writes about {format_bytes(estimate)} of trial files, "
            f"{format_bytes(free)} are free on {directory}; run fewer trials or choose "
            "another --out")


def _meminfo_available(path: Path = Path("/proc/meminfo")) -> int | None:
    try:
        for line in path.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_available() -> int | None:
    """Room left under a cgroup v2 memory limit (containers), if there is one."""
    base = Path("/sys/fs/cgroup")
    try:
        limit = (base / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((base / "memory.current").read_text().strip()))
    except (OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Memory available to this process [bytes]: ``MemAvailable`` of ``/proc/meminfo``
    (else the free physical pages of ``os.sysconf``), capped by a cgroup limit; None if
    the platform tells nothing."""
    avail = _meminfo_available()
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            avail = None
    cg = _cgroup_available()
    if cg is not None:
        avail = cg if avail is None else min(avail, cg)
    return avail


def format_bytes(n: float) -> str:
    """``1536`` -> ``'1.5 kB'`` (powers of 1024)."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def check_memory(estimate: int, what: str, available: int | None = None) -> None:
    """Raise :class:`~ilc_opt.errors.ValueRangeError` if ``estimate`` exceeds the available
    memory (``available`` default: :func:`available_memory`; unknown: no check)."""
    avail = available_memory() if available is None else available
    if avail is not None and estimate > avail:
        raise ValueRangeError(
            f"{what}: needs about {format_bytes(estimate)} of memory, the machine has "
            f"{format_bytes(avail)} available; use a shorter trial, a larger dt or fewer "
            "trials")
