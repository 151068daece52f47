"""The ROS ENU/FLU topic preset: a ``nav_msgs/msg/Odometry`` topic -> the quadrotor labels.

ROS (REP 103, REP 105) and the toolkit's quadrotor model use other frames:

==========================  ===================================  ==========================
quantity                    ROS                                  toolkit
==========================  ===================================  ==========================
world frame                 ENU (x east, y north, z up)          NED (x north, y east, z down)
body frame                  FLU (x forward, y left, z up)        FRD (x forward, y right, z down)
attitude                    quaternion ``(x, y, z, w)``,         Z-Y-X Euler angles
                            Hamilton, body FLU -> world ENU      ``phi, theta, psi`` of FRD -> NED
Odometry twist              in the child (body FLU) frame        velocities in NED, rates FRD
==========================  ===================================  ==========================

With ``A = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (ENU -> NED, its own inverse) and
``B = diag(1, -1, -1)`` (FLU -> FRD, its own inverse):

* position ``p_ned = A p_enu``;
* rotation ``R_ned = A R_enu B`` (``R_enu`` the rotation matrix of the quaternion), read as
  ``R_ned = Rz(psi) Ry(theta) Rx(phi)``; psi unwrapped. A level vehicle nose north has
  ROS yaw +pi/2 and toolkit ``psi = 0``; nose east: ROS yaw 0, ``psi = pi/2``;
* body rates ``[p, q, r]_frd = B w_flu`` (roll rate unchanged, pitch and yaw rates negated);
  for the ``euler`` model converted to Euler-angle rates as in :mod:`.px4`;
* velocity: Odometry's ``twist.twist.linear`` is in the body frame (REP 105), so
  ``v_ned = R_ned B v_flu``; ``velocity_frame="world"`` reads an ENU world-frame velocity
  (``v_ned = A v_enu``, as some stacks publish).

Fields read (``ODOM`` the topic, default ``/odom``): ``ODOM.pose.pose.position.{x,y,z}``,
``ODOM.pose.pose.orientation.{x,y,z,w}``, ``ODOM.twist.twist.linear.{x,y,z}``,
``ODOM.twist.twist.angular.{x,y,z}``. The ILC input and the wrench signals come from their own
topics through ``--map`` (``v_U1=/ilc/input.data[0]``); an optional rotor-speed topic
(``rotors``, a ``Float64MultiArray``-like ``data[0..3]`` in rad/s) gives the extras
``omega1..4`` and ``U1..U4 = A_rot omega^2`` with the vehicle's allocation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ...errors import ValueRangeError
from ...io.logs.trial_log import Series
from .px4 import angular_rate_series, topic_series
from .vehicle import QuadrotorParams

__all__ = ["RosEnuPreset", "ros_enu_preset", "ENU_TO_NED", "FLU_TO_FRD", "enu_flu_to_ned_frd"]

#: ENU -> NED world-frame map (a permutation with a sign; its own inverse)
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FLU -> FRD body-frame map (the rotation by pi about x; its own inverse)
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_flu_to_ned_frd(quat_xyzw: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``(n, 3)`` [phi, theta, psi] of the FRD -> NED rotation of ROS
    quaternions ``(n, 4)`` ``(x, y, z, w)`` (body FLU -> world ENU); psi unwrapped."""
    R_enu = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    R_ned = ENU_TO_NED @ R_enu @ FLU_TO_FRD
    psi, theta, phi = Rotation.from_matrix(R_ned).as_euler("ZYX").T
    return np.stack([phi, theta, np.unwrap(psi)], axis=1)


def _get(series: dict[str, Series], name: str) -> Series:
    return topic_series(series, name, "ROS ENU preset")


@dataclass(frozen=True)
class RosEnuPreset:
    """Derive the quadrotor labels from a ROS Odometry topic (see the module docstring).

    Parameters
    ----------
    rates : ``"euler"`` (the ``euler`` model's Euler-angle rates) or ``"body"`` (``p, q, r``).
    odom : the ``nav_msgs/msg/Odometry`` topic.
    velocity_frame : ``"body"`` (REP 105: the twist in the child frame, FLU) or ``"world"``
        (an ENU world-frame velocity).
    rotors : optional topic with the four rotor speeds [rad/s] in ``data[0..3]``.
    allocation : ``(4, 4)`` allocation ``U = A omega^2`` of that topic's rotor order
        (default: the Hummingbird's '+' mixing).
    """

    rates: str = "euler"
    odom: str = "/odom"
    velocity_frame: str = "body"
    rotors: str | None = None
    allocation: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.velocity_frame not in ("body", "world"):
            raise ValueRangeError(f"ROS ENU preset: velocity_frame={self.velocity_frame!r}, "
                                  "expected 'body' or 'world'")

    @property
    def extras(self) -> tuple[str, ...]:
        """Derived plant-side signals kept in the trial's extras."""
        return ("omega1", "omega2", "omega3", "omega4") if self.rotors else ()

    def __call__(self, series: dict[str, Series]) -> dict[str, Series]:
        o = self.odom
        out: dict[str, Series] = {}
        pos = [_get(series, f"{o}.pose.pose.position.{c}") for c in "xyz"]
        p_ned = np.stack([s.v for s in pos], axis=1) @ ENU_TO_NED.T
        for i, lab in enumerate(("x", "y", "z")):
            out[lab] = Series(pos[0].t, p_ned[:, i], f"{o}.pose.pose.position (ENU) -> {lab}")
        qs = [_get(series, f"{o}.pose.pose.orientation.{c}") for c in "xyzw"]
        quat = np.stack([s.v for s in qs], axis=1)
        eul = enu_flu_to_ned_frd(quat)
        tq = qs[0].t
        for i, lab in enumerate(("phi", "theta", "psi")):
            out[lab] = Series(tq, eul[:, i], f"{o}.pose.pose.orientation (ENU/FLU) -> {lab}")
        lin = [_get(series, f"{o}.twist.twist.linear.{c}") for c in "xyz"]
        v = np.stack([s.v for s in lin], axis=1)
        tv = lin[0].t
        if self.velocity_frame == "world":
            v_ned = v @ ENU_TO_NED.T
        else:
            q_at = np.stack([np.interp(tv, tq, quat[:, i]) for i in range(4)], axis=1)
            R_ned = ENU_TO_NED @ Rotation.from_quat(q_at).as_matrix() @ FLU_TO_FRD
            v_ned = np.einsum("tij,tj->ti", R_ned, v @ FLU_TO_FRD.T)
        for i, lab in enumerate(("dx", "dy", "dz")):
            out[lab] = Series(tv, v_ned[:, i], f"{o}.twist.twist.linear -> {lab}")
        ang = [_get(series, f"{o}.twist.twist.angular.{c}") for c in "xyz"]
        tw = ang[0].t
        pqr = np.stack([s.v for s in ang], axis=1) @ FLU_TO_FRD.T
        names, vals = angular_rate_series(self.rates, tw, pqr, tq, eul)
        for i, lab in enumerate(names):
            out[lab] = Series(tw, vals[:, i], f"{o}.twist.twist.angular (FLU) -> {lab}")
        if self.rotors:
            rs = [_get(series, f"{self.rotors}.data[{i}]") for i in range(4)]
            om = np.stack([s.v for s in rs], axis=1)
            A = (QuadrotorParams().mixing() if self.allocation is None
                 else np.asarray(self.allocation, dtype=float))
            U = (om**2) @ A.T
            for i in range(4):
                out[f"omega{i + 1}"] = Series(rs[i].t, om[:, i], f"{rs[i].source}")
                out[f"U{i + 1}"] = Series(rs[i].t, U[:, i], f"{self.rotors} -> U{i + 1}")
        return out


def ros_enu_preset(layout: Any) -> RosEnuPreset:
    """The ROS ENU/FLU preset for a problem's trial layout: body rates ``p, q, r`` when the
    model has them as states, Euler-angle rates otherwise."""
    return RosEnuPreset(rates="body" if "p" in layout.state_labels else "euler")
