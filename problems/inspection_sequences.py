"""Two or three inspection sequences in one flight, docking and recharging between them.

The full task of thesis 5.3 (fig. 5.3): "only 2-3 sequences of operation from (i) to (iii)
can be performed ... with recharging". Along a line of pylons (NED metres, conductor
spans between their tops), sequence ``k`` (``k = 0 .. sequences-1``) takes off from the
previous charger (the start pad for ``k = 0``), holds beside the insulator of pylon
``k`` for 3 s facing it, passes 1 m above the pylon top, follows the conductor span to
pylon ``k + 1`` in its 0.1 m tube, docks at rest on the charger beside pylon ``k + 1``
and stays there for ``recharge`` seconds (a :class:`Recharge` segment whose group keeps
the vehicle within ``rest_tol`` of the charger in position and velocity). Each sequence
lasts 34 s; T = 34 s x ``sequences``.

Everything else is the inspection problem of ``opl_inspection.py``: the Hummingbird with
an LQR about hover, the mismatched plant (mass +10 %, inertia +15 %, thrust -5 %),
steady wind, seeded gusts, 1 cm position noise, gyroscopic effects, rotor saturation and
constrained point-to-point NOILC under a trust region and back-off.
"""

from __future__ import annotations

import numpy as np

from ilc_opt import Problem, ValueRangeError
from ilc_opt.domains.quadrotor import QUADROTOR_DEFAULTS, inspection_problem, with_tube
from ilc_opt.domains.quadrotor.tasks import (
    Dock,
    FollowConductor,
    Hold,
    Recharge,
    Task,
    Transition,
)
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {
    **QUADROTOR_DEFAULTS,
    "sequences": 2,          # 2 or 3 inspection sequences
    "tube": 0.1,             # conductor tube radius [m]
    "recharge": 4.0,         # time at rest on each charger [s]
    "rest_tol": 0.05,        # recharge position [m] / velocity [m/s] tolerance
}

#: pylon tops (NED, m): a line of pylons heading east-north-east
PYLONS = np.array([[0.0, 0.0, -6.0], [14.0, 4.0, -6.5], [28.0, 8.0, -6.0], [42.0, 12.0, -6.5]])
#: insulator hold offset from a pylon top (beside it, to the west of the line), heading
INSULATOR = np.array([-0.8, -1.5, 0.0])
#: charger beside each pylon (on the ground-level platform, 1 m up)
CHARGER = np.array([1.0, -2.0, 0.0])
START = np.array([-3.0, -3.0, -1.0])
SEQUENCE = 34.0  # [s]


def sequences_task(sequences: int = 2, time_scale: float = 1.0, tube: float = 0.1,
                   recharge: float = 4.0, rest_tol: float = 0.05) -> Task:
    """The flight of ``sequences`` inspection sequences (see the module docstring)."""
    if sequences not in (2, 3):
        raise ValueRangeError(f"--set sequences={sequences}: expected 2 or 3")
    if not 0 < recharge <= 6.0:
        raise ValueRangeError(f"--set recharge={recharge}: expected 0 < recharge <= 6 s")
    s = time_scale
    segments: list = []
    for k in range(sequences):
        t0 = k * SEQUENCE
        pylon, nxt = PYLONS[k], PYLONS[k + 1]
        charger = np.array([*(nxt + CHARGER)[:2], -1.0])
        segments += [
            Hold(f"insulator_{k + 1}", position=pylon + INSULATOR, yaw=np.pi / 2,
                 start=(t0 + 6.0) * s, duration=3.0 * s),
            Transition(f"junction_{k + 1}", position=pylon + [0.0, 0.0, -1.0],
                       time=(t0 + 12.0) * s),
            FollowConductor(f"span_{k + 1}", start_point=pylon, end_point=nxt,
                            start_time=(t0 + 13.0) * s, end_time=(t0 + 23.0) * s,
                            standoff=1.0, subsample=10),
            Dock(f"charger_{k + 1}", position=charger, time=(t0 + 29.0) * s),
            Recharge(f"recharge_{k + 1}", start=(t0 + 29.0) * s, duration=recharge * s,
                     tol=rest_tol, subsample=10),
        ]
    task = Task(name="inspection_sequences", T=SEQUENCE * sequences * s,
                start_position=START, start_yaw=0.0, segments=segments)
    return with_tube(task, tube)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = sequences_task(s["sequences"], s["time_scale"], s["tube"], s["recharge"],
                          s["rest_tol"])
    return inspection_problem(task, s, name="inspection_sequences")
