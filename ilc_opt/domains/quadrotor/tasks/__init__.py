"""Power-line inspection tasks (thesis 5.3; docs/theory/tasks.rst).

Describe a flight as named segments (:class:`Hold`, :class:`Transition`,
:class:`FollowConductor`, :class:`Dock`, :class:`Recharge`) in a :class:`Task` and compile
it with :func:`compile_task` into a smooth nominal trajectory, a point-to-point reference,
named constraint groups and a metrics specification.
"""

from .compile import (
    EULER_STATE_LABELS,
    CompiledTask,
    VehicleLimits,
    compile_task,
    segment_label,
    validate_task,
)
from .metrics import (
    CABLE_DEVIATION_MAX,
    DOCK_POSITION_ERROR,
    DOCK_SPEED,
    WAYPOINT_ERROR_MAX,
    CableSpec,
    DockSpec,
    MetricsSpec,
    WaypointSpec,
    cable_deviation,
    dock_errors,
    task_metric_specs,
    task_metrics,
    waypoint_errors,
)
from .segments import Dock, FollowConductor, Hold, Recharge, Segment, Task, Transition, flight_line
from .trajectory import PathPiece, cruise, evaluate_path, min_jerk

__all__ = [
    "Hold",
    "Transition",
    "FollowConductor",
    "Dock",
    "Recharge",
    "Segment",
    "Task",
    "flight_line",
    "VehicleLimits",
    "CompiledTask",
    "compile_task",
    "validate_task",
    "segment_label",
    "EULER_STATE_LABELS",
    "MetricsSpec",
    "WaypointSpec",
    "CableSpec",
    "DockSpec",
    "waypoint_errors",
    "cable_deviation",
    "dock_errors",
    "task_metrics",
    "task_metric_specs",
    "WAYPOINT_ERROR_MAX",
    "CABLE_DEVIATION_MAX",
    "DOCK_POSITION_ERROR",
    "DOCK_SPEED",
    "PathPiece",
    "min_jerk",
    "cruise",
    "evaluate_path",
]
