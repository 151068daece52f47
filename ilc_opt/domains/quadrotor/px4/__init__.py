"""PX4 in the quadrotor domain: its log topics, a model of its controllers, PX4 as a plant.

* :mod:`.preset` maps PX4's uORB topics onto the quadrotor problems' labels (``--preset px4``
  of ``ilc-opt update``);
* :mod:`.cascade` is PX4's multicopter control cascade closed around SIH's quadrotor, in
  CasADi, with PX4's parameter names (:class:`PX4Params`);
* :mod:`.sitl`, :mod:`.link`, :mod:`.flight`, :mod:`.flight_log` and :mod:`.plant` start PX4
  SITL, talk MAVLink to it, fly a trial's setpoints paced by the vehicle's clock and read the
  flight back from its ULog (:class:`PX4SitlPlant`);
* :mod:`.problem` and :mod:`.domain` build a PX4 task problem (:func:`px4_problem`) and what
  it measures and plots (:class:`PX4Domain`).
"""

from .cascade import (
    PX4_PARAM_LABELS,
    PX4_SIGNAL_LABELS,
    PX4_STATE_LABELS,
    SETPOINT_LABELS,
    PX4Params,
    px4_allocation_matrix,
    px4_closed_loop,
    px4_hover_state,
    px4_initial_state,
)
from .domain import PX4Domain
from .plant import PX4SitlPlant, PX4Trial
from .preset import (
    PX4Preset,
    angular_rate_series,
    body_to_euler_rates,
    px4_preset,
    px4_quad_x_allocation,
    quat_to_euler,
    topic_series,
)
from .problem import PX4_DEFAULTS, nominal_setpoints, px4_limit_groups, px4_problem
from .sitl import SitlError, SitlInstance, find_run_sitl, start_sitl

__all__ = ["PX4Preset", "px4_preset", "quat_to_euler", "body_to_euler_rates",
           "angular_rate_series", "px4_quad_x_allocation", "topic_series",
           "PX4Params", "SETPOINT_LABELS", "PX4_STATE_LABELS", "PX4_PARAM_LABELS",
           "PX4_SIGNAL_LABELS", "px4_closed_loop", "px4_initial_state", "px4_hover_state",
           "px4_allocation_matrix", "PX4Domain", "PX4SitlPlant", "PX4Trial", "PX4_DEFAULTS",
           "px4_problem", "px4_limit_groups", "nominal_setpoints", "SitlError",
           "SitlInstance", "find_run_sitl", "start_sitl"]
