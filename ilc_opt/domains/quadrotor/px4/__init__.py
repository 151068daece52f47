"""PX4 in the quadrotor domain: its log topics, and PX4 flown as a plant.

:mod:`.preset` maps PX4's uORB topics onto the quadrotor problems' labels (``--preset px4``
of ``ilc-opt update``).
"""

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
           "angular_rate_series", "px4_quad_x_allocation", "topic_series"]
