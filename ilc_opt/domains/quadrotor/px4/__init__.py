"""PX4 in the quadrotor domain: its log topics, a model of its controllers, PX4 as a plant.

* :mod:`.preset` maps PX4's uORB topics onto the quadrotor problems' labels (``--preset px4``
  of ``ilc-opt update``);
* :mod:`.cascade` is PX4's multicopter control cascade closed around SIH's quadrotor, in
  CasADi, with PX4's parameter names (:class:`PX4Params`).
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
from .preset import (
    PX4Preset,
    angular_rate_series,
    body_to_euler_rates,
    px4_preset,
    px4_quad_x_allocation,
    quat_to_euler,
    topic_series,
)

__all__ = ["PX4Preset", "px4_preset", "quat_to_euler", "body_to_euler_rates",
           "angular_rate_series", "px4_quad_x_allocation", "topic_series",
           "PX4Params", "SETPOINT_LABELS", "PX4_STATE_LABELS", "PX4_PARAM_LABELS",
           "PX4_SIGNAL_LABELS", "px4_closed_loop", "px4_initial_state", "px4_hover_state",
           "px4_allocation_matrix"]
