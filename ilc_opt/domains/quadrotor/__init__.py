"""The quadrotor domain: models, inspection tasks, their constraints, metrics and plots.

* :mod:`.vehicle` -- the quadrotor models (:func:`quadrotor`, :class:`QuadrotorParams`);
* :mod:`.controllers` -- the integral backstepping attitude controller (:class:`Backstepping`);
* :mod:`.tasks` -- inspection tasks (segments, compiler, task metrics);
* :mod:`.constraints` -- rotor-speed limits, conductor line/plane/tube, docking, waypoint holds;
* :mod:`.cascade` -- :class:`CascadedPID`, the cascaded position/attitude PID feedback;
* :mod:`.domain` -- :class:`QuadrotorDomain`, the metrics and plots of a flight;
* :mod:`.plots` -- the 3-D flight path and rotor-speed plots;
* :mod:`.problem` -- :func:`inspection_problem`, the task problems of ``problems/``;
* :mod:`.px4`, :mod:`.ros` -- log presets (PX4 NED/FRD topics, ROS ENU/FLU odometry);
* :mod:`.rotorpy_plant` -- RotorPy as a plant (``--set plant=rotorpy``, the ``rotorpy``
  extra).
"""

from .cascade import CascadedPID
from .constraints import (
    RotorSpeedLimits,
    cable_line,
    cable_plane,
    cable_tube,
    docking,
    rotor_speed_limits,
    waypoint_hold,
)
from .controllers import Backstepping, reference_derivatives
from .domain import ROTOR_SPEED_MAX, ROTOR_SPEED_MIN, UNITS, QuadrotorDomain
from .plots import plot_flight_path_3d, plot_rotor_speeds, task_scene
from .problem import QUADROTOR_DEFAULTS, inspection_problem, with_tube
from .vehicle import (
    HEADING_FRAME,
    LAYOUTS,
    MOTOR_TF,
    VARIANTS,
    WIND_FORCES,
    QuadrotorModel,
    QuadrotorParams,
    quadrotor,
    thesis_disturbance_torque,
)

__all__ = [
    "QuadrotorParams",
    "QuadrotorModel",
    "CascadedPID",
    "quadrotor",
    "VARIANTS",
    "MOTOR_TF",
    "WIND_FORCES",
    "HEADING_FRAME",
    "LAYOUTS",
    "thesis_disturbance_torque",
    "Backstepping",
    "reference_derivatives",
    "RotorSpeedLimits",
    "rotor_speed_limits",
    "cable_line",
    "cable_plane",
    "cable_tube",
    "docking",
    "waypoint_hold",
    "QuadrotorDomain",
    "ROTOR_SPEED_MIN",
    "ROTOR_SPEED_MAX",
    "UNITS",
    "plot_flight_path_3d",
    "plot_rotor_speeds",
    "task_scene",
    "QUADROTOR_DEFAULTS",
    "inspection_problem",
    "with_tube",
]
