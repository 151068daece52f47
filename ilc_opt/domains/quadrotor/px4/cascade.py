"""PX4's multicopter control cascade closed around SIH's quadrotor, as one CasADi model
(docs/theory/px4.rst).

:func:`px4_closed_loop` is the discrete map of what PX4 (SITL, ``sihsim_quadx``) does with
an offboard ``trajectory_setpoint`` ``s = (x, y, z, vx, vy, vz, ax, ay, az, yaw)`` (NED),
written from PX4's control laws with its parameter names (:class:`PX4Params`):

* **position P** (``MPC_XY_P``, ``MPC_Z_P``) plus the velocity feed-forward, the horizontal
  velocity limited by PX4's ``constrainXY`` (``MPC_XY_VEL_MAX``), the vertical one clamped
  to ``[-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]``;
* **velocity PID** (``MPC_*_VEL_P/I/D_ACC``) with the acceleration feed-forward, the D term
  on the low-passed (``MPC_VELD_LP``) difference quotient of the measured velocity, the
  vertical integrator clamped to ``+-g`` and frozen at the thrust limits, PX4's tracking
  anti-windup horizontally;
* **thrust vector** from the acceleration setpoint with ``MPC_THR_HOVER`` (decoupled as
  ``MPC_ACC_DECOUPLE``), the tilt limit ``MPC_TILTMAX_AIR``, the collective floor
  ``MPC_THR_MIN``, vertical priority with the margin ``MPC_THR_XY_MARG`` under
  ``MPC_THR_MAX``; the attitude setpoint from the thrust direction and the yaw setpoint;
* **attitude P** on quaternions, PX4's reduced attitude with the yaw weight
  ``MC_YAW_WEIGHT`` (``MC_ROLL_P``, ``MC_PITCH_P``, ``MC_YAW_P``), rates clamped to
  ``MC_*RATE_MAX``;
* **rate PID** (``MC_*RATE_P/I/D/FF/K``, integrator limits ``MC_*R_INT_LIM`` and PX4's
  i-factor) on the gyro low-passed by PX4's second-order filter (``IMU_GYRO_CUTOFF``), its
  D term on the low-passed (``IMU_DGYRO_CUTOFF``) derivative of the filtered rate, the yaw
  torque low-passed (``MC_YAW_TQ_CUTOFF``);
* **control allocation**: the pseudo-inverse of the rotor effectiveness (``CA_ROTOR*``)
  normalised as PX4 does, PX4's sequential desaturation (``MC_AIRMODE`` 0, 1 or 2), the
  motor commands clipped to ``[0, 1]``;
* **SIH**'s quadrotor: first-order motor lag (``SIH_T_TAU``), thrust ``SIH_T_MAX`` and yaw
  torque ``SIH_Q_MAX`` per unit command, arms ``SIH_L_ROLL``/``SIH_L_PITCH``, linear drag
  ``SIH_KDV``/``SIH_KDW``, ``SIH_MASS``, inertia ``SIH_I*``, gravity (Somigliana) at
  ``SIH_LOC_LAT0``; integrated as SIH does (explicit Euler velocity and rate, trapezoidal
  position, exponential-map attitude) at SIH's step ``1 / min(IMU_GYRO_RATEMAX,
  IMU_INTEG_RATE)``.

Rates (measured in a SITL ULog of this build, ``-s 4``): SIH, the gyro filter, the
attitude and the rate controller and the allocator run every SIH step (250 Hz, 4 ms);
EKF2 publishes ``vehicle_local_position`` every second IMU sample (125 Hz, 8 ms), which
triggers the position controller. One model sample ``dt`` (0.02 s) is ``dt / 4 ms``
substeps; the position controller runs at ``n_sub // 2`` evenly spread substeps (at
substeps 0 and 2 of 5: 8 and 12 ms apart, 100 Hz mean, against PX4's 125 Hz), each with
its own elapsed time as ``dt``. The setpoint ``ref + v`` is held over the sample. In
each substep PX4 computes from the state at the substep's start and SIH integrates with
those motor commands (lockstep: the motors of step k+1 come from the sensors of step k).

The non-smooth parts are PX4's own piecewise-smooth functions, written with CasADi's
``fmin``/``fmax``/``if_else`` (both branches evaluated, the untaken one's derivative
discarded), so the linearisation is exact except on the switching surfaces: the velocity
limits (``constrainXY``'s branches, the vertical clamp), the tilt limit (body z unchanged
below ``MPC_TILTMAX_AIR``, on the cone above), the collective floor, the vertical and
horizontal thrust saturation, the anti-windup switches, the integrator clamps, the
i-factor's ``max(0, .)``, the rate clamps, the desaturation gains, the motor clip, SIH's
angular-rate clamp (+-6 pi rad/s).

Left out (documented in docs/theory/px4.rst): EKF2 (the controllers see the true state,
no estimation delay or noise; SIH's sensor noise is not modelled), SIH's Earth rotation,
Coriolis and transport-rate terms, the ground contact, the PWM quantisation of the motor
commands (1/1000), the hover-thrust estimator (``MPC_USE_HTE``: the controller's hover
thrust is the parameter ``MPC_THR_HOVER``, set it to the estimate for a trial), the
allocator's saturation feedback to the rate integrators, the yaw-rate feed-forward
(``yawspeed`` is not an input: 0), takeoff/landing logic and the tilt-limit slew at
takeoff, the velocity low-pass and notch filters (``MPC_VEL_LP``, ``MPC_VEL_NF_FRQ``: must
be 0) and the gyro notch filters (``IMU_GYRO_NF*_FRQ``: must be 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import casadi as ca
import numpy as np

from ....core.model import Model
from ....errors import ModelError, ValueRangeError

__all__ = [
    "PX4Params",
    "SETPOINT_LABELS",
    "PX4_STATE_LABELS",
    "PX4_PARAM_LABELS",
    "PX4_SIGNAL_LABELS",
    "px4_closed_loop",
    "px4_initial_state",
    "px4_hover_state",
    "px4_allocation_matrix",
    "allocation_demand",
]

#: ``trajectory_setpoint`` fields the model takes (NED position, velocity, acceleration, yaw)
SETPOINT_LABELS = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")

#: the model's states, in order
PX4_STATE_LABELS = (
    # SIH rigid body: NED position and velocity, Z-Y-X Euler angles (psi unwrapped),
    # FRD body rates
    "x", "y", "z", "dx", "dy", "dz", "phi", "theta", "psi", "p", "q", "r",
    # SIH motor states (lagged normalised commands, PX4 motor numbering 1..4)
    "u1", "u2", "u3", "u4",
    # gyro low-pass (IMU_GYRO_CUTOFF, direct form II delay elements 1, 2 per axis)
    "gyro_lp1_p", "gyro_lp2_p", "gyro_lp1_q", "gyro_lp2_q", "gyro_lp1_r", "gyro_lp2_r",
    # last filtered rate (for the D-term difference quotient)
    "gyro_prev_p", "gyro_prev_q", "gyro_prev_r",
    # D-term low-pass states (IMU_DGYRO_CUTOFF): the angular acceleration the rate PID uses
    "dgyro_p", "dgyro_q", "dgyro_r",
    # rate-PID integrators, yaw torque low-pass (MC_YAW_TQ_CUTOFF)
    "rate_int_p", "rate_int_q", "rate_int_r", "yaw_torque_lp",
    # velocity-PID integrators [m/s^2], last measured velocity, D-term low-pass (MPC_VELD_LP)
    "vel_int_x", "vel_int_y", "vel_int_z",
    "vel_prev_x", "vel_prev_y", "vel_prev_z",
    "vel_deriv_x", "vel_deriv_y", "vel_deriv_z",
)

#: the model's symbolic parameters (SIH's vehicle, the controller's hover thrust)
PX4_PARAM_LABELS = ("SIH_MASS", "SIH_T_MAX", "SIH_Q_MAX", "SIH_L_ROLL", "SIH_L_PITCH",
                    "SIH_KDV", "SIH_KDW", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_T_TAU",
                    "MPC_THR_HOVER")

#: auxiliary signals, all of (x_t, u_t, w_t, p): what PX4 computes at the sample's start
PX4_SIGNAL_LABELS = (
    "m1", "m2", "m3", "m4",                      # allocator output before the clip
    "md1", "md2", "md3", "md4",                  # allocator demand before desaturation
    "thrust_sp",                                 # collective normalised thrust |thr_sp|
    "tilt", "cos_tilt",                          # tilt of the thrust setpoint [rad], cosine
    "tilt_att",                                  # tilt of the vehicle [rad]
    *(f"sp_{lab}" for lab in SETPOINT_LABELS),   # the setpoint PX4 receives, ref + v
    "vel_sp_x", "vel_sp_y", "vel_sp_z",          # after position P and the velocity limits
    "acc_sp_x", "acc_sp_y", "acc_sp_z",          # velocity PID output + feed-forward
    "thr_sp_x", "thr_sp_y", "thr_sp_z",          # NED thrust vector setpoint (saturated)
    "rate_sp_p", "rate_sp_q", "rate_sp_r",       # attitude controller output [rad/s]
    "torque_sp_p", "torque_sp_q", "torque_sp_r",  # rate controller output (normalised)
)

#: PX4's standard gravity (CONSTANTS_ONE_G), used by the position controller
G_PX4 = 9.80665
#: the position controller runs on every n-th SIH step (EKF2's 8 ms at 4 ms IMU samples)
POS_PERIOD_STEPS = 2
_MINIMUM_YAW_MARGIN = 0.15  # ControlAllocationSequentialDesaturation


@dataclass(frozen=True)
class PX4Params:
    """Every PX4 parameter the model uses, under its PX4 name, with the defaults of this
    SITL build (PX4 752ecd3d, airframe ``10040_sihsim_quadx``, read from its ULog).

    Units as PX4's: gains in PX4's units, angles of the limits in degrees, rates in deg/s,
    cut-off frequencies in Hz, SIH in SI units. ``CA_ROTORi_*`` are the rotor geometry
    (positions ``PX, PY`` [m], thrust coefficient ``CT``, moment ratio ``KM``; axes
    assumed ``(0, 0, -1)``).

    Examples
    --------
    >>> P = PX4Params.from_parameters({"SIH_MASS": 1.2, "NOT_A_PX4_NAME": 3.0})
    >>> P.SIH_MASS, P.MPC_XY_P
    (1.2, 0.95)
    >>> round(PX4Params().hover_thrust(), 4)   # m g / (4 SIH_T_MAX) at SIH_LOC_LAT0
    0.4904
    """

    # position and velocity control (mc_pos_control)
    MPC_XY_P: float = 0.95
    MPC_Z_P: float = 1.0
    MPC_XY_VEL_P_ACC: float = 1.8
    MPC_XY_VEL_I_ACC: float = 0.4
    MPC_XY_VEL_D_ACC: float = 0.2
    MPC_Z_VEL_P_ACC: float = 4.0
    MPC_Z_VEL_I_ACC: float = 2.0
    MPC_Z_VEL_D_ACC: float = 0.0
    MPC_XY_VEL_MAX: float = 12.0
    MPC_Z_VEL_MAX_UP: float = 3.0
    MPC_Z_VEL_MAX_DN: float = 1.5
    MPC_THR_HOVER: float = 0.5
    MPC_THR_MIN: float = 0.12
    MPC_THR_MAX: float = 1.0
    MPC_THR_XY_MARG: float = 0.3
    MPC_TILTMAX_AIR: float = 45.0
    MPC_ACC_HOR_MAX: float = 5.0  # not in the model: the limit of px4_limit_groups
    MPC_ACC_DECOUPLE: float = 1.0
    MPC_VELD_LP: float = 5.0
    MPC_VEL_LP: float = 0.0
    MPC_VEL_NF_FRQ: float = 0.0
    # attitude control (mc_att_control)
    MC_ROLL_P: float = 4.0
    MC_PITCH_P: float = 4.0
    MC_YAW_P: float = 2.8
    MC_YAW_WEIGHT: float = 0.4
    MC_ROLLRATE_MAX: float = 220.0
    MC_PITCHRATE_MAX: float = 220.0
    MC_YAWRATE_MAX: float = 200.0
    # rate control (mc_rate_control)
    MC_ROLLRATE_P: float = 0.15
    MC_ROLLRATE_I: float = 0.2
    MC_ROLLRATE_D: float = 0.003
    MC_ROLLRATE_FF: float = 0.0
    MC_ROLLRATE_K: float = 1.0
    MC_PITCHRATE_P: float = 0.15
    MC_PITCHRATE_I: float = 0.2
    MC_PITCHRATE_D: float = 0.003
    MC_PITCHRATE_FF: float = 0.0
    MC_PITCHRATE_K: float = 1.0
    MC_YAWRATE_P: float = 0.2
    MC_YAWRATE_I: float = 0.1
    MC_YAWRATE_D: float = 0.0
    MC_YAWRATE_FF: float = 0.0
    MC_YAWRATE_K: float = 1.0
    MC_RR_INT_LIM: float = 0.3
    MC_PR_INT_LIM: float = 0.3
    MC_YR_INT_LIM: float = 0.3
    MC_YAW_TQ_CUTOFF: float = 2.0
    # gyro filtering (sensors/vehicle_angular_velocity) and the IMU rate
    IMU_GYRO_CUTOFF: float = 40.0
    IMU_DGYRO_CUTOFF: float = 20.0
    IMU_GYRO_NF0_FRQ: float = 0.0
    IMU_GYRO_NF1_FRQ: float = 0.0
    IMU_GYRO_RATEMAX: float = 800.0
    IMU_INTEG_RATE: float = 250.0
    # control allocation (control_allocator), quad-X of the sihsim_quadx airframe
    MC_AIRMODE: float = 0.0
    CA_ROTOR_COUNT: float = 4.0
    CA_ROTOR0_PX: float = 1.0
    CA_ROTOR0_PY: float = 1.0
    CA_ROTOR0_CT: float = 6.5
    CA_ROTOR0_KM: float = 0.05
    CA_ROTOR1_PX: float = -1.0
    CA_ROTOR1_PY: float = -1.0
    CA_ROTOR1_CT: float = 6.5
    CA_ROTOR1_KM: float = 0.05
    CA_ROTOR2_PX: float = 1.0
    CA_ROTOR2_PY: float = -1.0
    CA_ROTOR2_CT: float = 6.5
    CA_ROTOR2_KM: float = -0.05
    CA_ROTOR3_PX: float = -1.0
    CA_ROTOR3_PY: float = 1.0
    CA_ROTOR3_CT: float = 6.5
    CA_ROTOR3_KM: float = -0.05
    # SIH's quadrotor (simulator_sih)
    SIH_MASS: float = 1.0
    SIH_IXX: float = 0.025
    SIH_IYY: float = 0.025
    SIH_IZZ: float = 0.03
    SIH_IXY: float = 0.0
    SIH_IXZ: float = 0.0
    SIH_IYZ: float = 0.0
    SIH_T_MAX: float = 5.0
    SIH_Q_MAX: float = 0.1
    SIH_L_ROLL: float = 0.2
    SIH_L_PITCH: float = 0.2
    SIH_KDV: float = 1.0
    SIH_KDW: float = 0.025
    SIH_T_TAU: float = 0.05
    SIH_LOC_LAT0: float = 47.397743
    SIH_VEHICLE_TYPE: float = 0.0

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The PX4 parameter names this class holds."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_parameters(cls, values: Mapping[str, float]) -> PX4Params:
        """The parameters found in ``values`` (``{PX4 name: value}``, e.g. a ULog's
        ``initial_parameters``), the defaults for the others; unknown names are ignored.
        ValueRangeError on a non-finite value of a used name."""
        known = set(cls.names())
        kw: dict[str, float] = {}
        for key, val in values.items():
            if key in known:
                try:
                    v = float(val)
                except (TypeError, ValueError):
                    raise ValueRangeError(f"PX4 parameter {key}: not a number ({val!r})") \
                        from None
                if not math.isfinite(v):
                    raise ValueRangeError(f"PX4 parameter {key}: non-finite value {v}")
                kw[key] = v
        return cls(**kw)

    @classmethod
    def from_ulog(cls, path: str | Path) -> PX4Params:
        """The parameters of a ULog file (its initial parameters, read with pyulog)."""
        try:
            from pyulog import ULog
        except ImportError:  # pragma: no cover - the px4 extra
            raise ValueRangeError("reading ULog files needs pyulog: pip install "
                                  "ilc_opt[px4]") from None
        p = Path(path)
        if not p.is_file():
            raise ValueRangeError(f"ULog {str(p)!r}: no such file")
        try:
            ulog = ULog(str(p), [])  # definitions and parameters only
        except Exception as exc:  # pyulog raises plain exceptions on a corrupt file
            raise ValueRangeError(f"ULog {str(p)!r}: cannot be parsed ({exc})") from None
        params = dict(ulog.initial_parameters)
        if not params:
            raise ValueRangeError(f"ULog {str(p)!r}: holds no parameters")
        return cls.from_parameters(params)

    # ------------------------------------------------------------ derived values
    def gravity(self) -> float:
        """SIH's gravity [m/s^2]: Somigliana's formula at latitude ``SIH_LOC_LAT0``."""
        s2 = math.sin(math.radians(self.SIH_LOC_LAT0)) ** 2
        return 9.7803253359 * (1 + 0.001931851353 * s2) / math.sqrt(1 - 0.0066943799901 * s2)

    def hover_thrust(self) -> float:
        """The collective normalised thrust that holds SIH's vehicle:
        ``SIH_MASS g / (4 SIH_T_MAX)`` (PX4's hover thrust estimator converges to it)."""
        return self.SIH_MASS * self.gravity() / (4.0 * self.SIH_T_MAX)

    def sih_step(self) -> float:
        """SIH's (and the inner loops') step [s]: ``1 / min(IMU_GYRO_RATEMAX,
        IMU_INTEG_RATE)`` rounded to microseconds, within [0.5, 5] ms, as SIH's lockstep
        loop."""
        rate = min(self.IMU_GYRO_RATEMAX, self.IMU_INTEG_RATE)
        if rate <= 0:
            rate = 400.0
        us = min(max(int(round(1e6 / rate)), 500), 5000)
        return us * 1e-6

    def param_values(self) -> dict[str, float]:
        """The model's symbolic parameters (:data:`PX4_PARAM_LABELS`) at these values."""
        return {k: float(getattr(self, k)) for k in PX4_PARAM_LABELS}


# ------------------------------------------------------------------ quaternion algebra
def _qmul(a: Sequence[ca.SX], b: Sequence[ca.SX]) -> list[ca.SX]:
    """Hamilton product (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw]


def _qconj(a: Sequence[ca.SX]) -> list[ca.SX]:
    return [a[0], -a[1], -a[2], -a[3]]


def _qdcm(q: Sequence[ca.SX]) -> list[list[ca.SX]]:
    """Rotation matrix (rows) of a unit quaternion: body -> world."""
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def _euler_quat(phi: ca.SX, theta: ca.SX, psi: ca.SX) -> list[ca.SX]:
    """Quaternion of R = Rz(psi) Ry(theta) Rx(phi)."""
    cr, sr = ca.cos(phi / 2), ca.sin(phi / 2)
    cp, sp = ca.cos(theta / 2), ca.sin(theta / 2)
    cy, sy = ca.cos(psi / 2), ca.sin(psi / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def _quat_euler(q: Sequence[ca.SX], psi_prev: ca.SX) -> list[ca.SX]:
    """Z-Y-X Euler angles of a unit quaternion; psi continued from ``psi_prev``
    (unwrapped: psi_prev + the wrapped difference)."""
    w, x, y, z = q
    phi = ca.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = ca.asin(ca.fmin(ca.fmax(2 * (w * y - z * x), -1.0), 1.0))
    psi_w = ca.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    d = psi_w - psi_prev
    return [phi, theta, psi_prev + ca.atan2(ca.sin(d), ca.cos(d))]


def _rotvec_quat(v: Sequence[ca.SX]) -> list[ca.SX]:
    """exp of the rotation vector ``v`` (PX4's Quatf(AxisAnglef(v))), smooth at 0:
    ``(cos(a/2), sin(a/2)/a v)``, a = |v|, by its Taylor series below a = 1e-3."""
    a2 = v[0] ** 2 + v[1] ** 2 + v[2] ** 2
    a = ca.sqrt(ca.if_else(a2 < 1e-6, 1.0, a2))
    c = ca.if_else(a2 < 1e-6, 1 - a2 / 8 + a2 * a2 / 384, ca.cos(a / 2))
    s = ca.if_else(a2 < 1e-6, 0.5 - a2 / 48 + a2 * a2 / 3840, ca.sin(a / 2) / a)
    return [c, s * v[0], s * v[1], s * v[2]]


def _clamp(v: ca.SX, lo: float | ca.SX, hi: float | ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(v, lo), hi)


# ------------------------------------------------------------------ PX4 pieces
def px4_allocation_matrix(params: PX4Params) -> np.ndarray:
    """PX4's normalised mixing matrix ``(4, 6)``: columns roll, pitch, yaw torque, thrust
    x, y, z, from the effectiveness of the ``CA_ROTORi`` geometry (moment
    ``CT p x a - CT KM a``, thrust ``CT a``, axis ``a = (0, 0, -1)``): its pseudo-inverse,
    roll and pitch columns scaled by ``max_j sqrt(|col_j|^2 / (n_j / 2))``, yaw by its
    largest entry, each thrust column by its mean non-zero magnitude, entries below 1e-3
    set to 0 (ControlAllocationPseudoInverse).

    >>> np.round(px4_allocation_matrix(PX4Params())[0], 4)  # motor 1: front right, CCW
    array([-0.7071,  0.7071,  1.    ,  0.    ,  0.    , -1.    ])
    """
    n = int(params.CA_ROTOR_COUNT)
    if n != 4:
        raise ModelError(f"px4_closed_loop: a quadrotor needs CA_ROTOR_COUNT = 4, got {n}")
    B = np.zeros((6, n))
    axis = np.array([0.0, 0.0, -1.0])
    for i in range(n):
        pos = np.array([getattr(params, f"CA_ROTOR{i}_PX"), getattr(params, f"CA_ROTOR{i}_PY"),
                        0.0])
        ct, km = getattr(params, f"CA_ROTOR{i}_CT"), getattr(params, f"CA_ROTOR{i}_KM")
        B[:3, i] = ct * np.cross(pos, axis) - ct * km * axis
        B[3:, i] = ct * axis
    mix = np.linalg.pinv(B)
    scale = np.ones(6)
    nz_r = max(int(np.sum(np.abs(mix[:, 0]) > 1e-3)), 0)
    nz_p = max(int(np.sum(np.abs(mix[:, 1]) > 1e-3)), 0)
    rs = math.sqrt(np.sum(mix[:, 0] ** 2) / (nz_r / 2)) if nz_r else 1.0
    ps = math.sqrt(np.sum(mix[:, 1] ** 2) / (nz_p / 2)) if nz_p else 1.0
    scale[0] = scale[1] = max(rs, ps)
    scale[2] = float(np.max(mix[:, 2]))
    scale[5] = 1.0
    for ax in (2, 1, 0):
        col = np.abs(mix[:, 3 + ax])
        nz = int(np.sum(col > np.finfo(np.float32).eps))
        scale[3 + ax] = col.sum() / nz if nz else scale[5]
    if scale[0] > 1e-7:
        mix[:, 0] /= scale[0]
        mix[:, 1] /= scale[1]
    if scale[2] > 1e-7:
        mix[:, 2] /= scale[2]
    if scale[3] > 1e-7:
        mix[:, 3:] /= scale[3:]
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix


def _desaturate(sp: list[ca.SX], d: np.ndarray, lo: float, hi: float,
                increase_only: bool = False) -> list[ca.SX]:
    """PX4's desaturateActuators: shift ``sp`` along ``d`` by the gain
    ``k_min + k_max`` of the saturated entries (|d_i| >= 0.2), then by half the gain of
    the result; with ``increase_only`` no shift at all if the first gain is negative."""

    def gain(s: list[ca.SX]) -> ca.SX:
        ks: list[ca.SX] = []
        for i, di in enumerate(d):
            if abs(di) < 0.2:
                continue
            ks.append(ca.if_else(s[i] < lo, (lo - s[i]) / di, 0.0))
            ks.append(ca.if_else(s[i] > hi, (hi - s[i]) / di, 0.0))
        if not ks:
            return ca.SX(0.0)
        kmin, kmax = ca.SX(0.0), ca.SX(0.0)
        for k in ks:
            kmin, kmax = ca.fmin(kmin, k), ca.fmax(kmax, k)
        return kmin + kmax

    g1 = gain(sp)
    s1 = [sp[i] + g1 * d[i] for i in range(len(sp))]
    g2 = 0.5 * gain(s1)
    s2 = [s1[i] + g2 * d[i] for i in range(len(sp))]
    if increase_only:
        return [ca.if_else(g1 < 0, sp[i], s2[i]) for i in range(len(sp))]
    return s2


def allocation_demand(mix: np.ndarray, torque: Sequence[ca.SX] | np.ndarray,
                      thrust_z: ca.SX | np.ndarray) -> list[ca.SX] | np.ndarray:
    """The motor commands PX4's allocator is asked for, before any desaturation:
    ``md = M [tau_x, tau_y, tau_z, 0, 0, T_z]`` with ``M`` the normalised effectiveness
    inverse (:func:`px4_allocation_matrix`), ``tau`` the torque setpoint and ``T_z`` the body-z
    thrust setpoint (negative up). While every ``md_i`` lies in ``[0, 1]`` the allocator's
    output equals it; beyond, desaturation and the clip pin the output while ``md`` still
    says how far the demand lies outside. Symbolic (lists) or numeric (arrays ``(N, 3)``
    and ``(N,)``: the values logged in ``vehicle_torque_setpoint`` and
    ``vehicle_thrust_setpoint``, giving ``(N, 4)``)."""
    if isinstance(thrust_z, np.ndarray):
        tq = np.asarray(torque, dtype=float)
        return tq @ mix[:, :3].T + np.outer(thrust_z, mix[:, 5])
    return [sum((mix[i, j] * torque[j] for j in range(3) if mix[i, j] != 0.0), ca.SX(0.0))
            + mix[i, 5] * thrust_z for i in range(mix.shape[0])]


def _allocate(mix: np.ndarray, torque: Sequence[ca.SX], thrust_z: ca.SX,
              airmode: int) -> list[ca.SX]:
    """PX4's sequential-desaturation allocation (trim 0, motors in [0, 1])."""
    n = mix.shape[0]
    lo, hi = 0.0, 1.0
    c = [torque[0], torque[1], torque[2], ca.SX(0.0), ca.SX(0.0), thrust_z]
    tz, roll, pitch, yaw = mix[:, 5], mix[:, 0], mix[:, 1], mix[:, 2]

    def mix_axes(axes: Sequence[int]) -> list[ca.SX]:
        return [sum((mix[i, j] * c[j] for j in axes if mix[i, j] != 0.0), ca.SX(0.0))
                for i in range(n)]

    def mix_yaw(sp: list[ca.SX]) -> list[ca.SX]:
        sp = [sp[i] + yaw[i] * c[2] for i in range(n)]
        sp = _desaturate(sp, yaw, lo, hi + (hi - lo) * _MINIMUM_YAW_MARGIN)
        return _desaturate(sp, tz, lo, hi, increase_only=True)

    if airmode == 1:
        sp = _desaturate(mix_axes((0, 1, 3, 4, 5)), tz, lo, hi)
        return mix_yaw(sp)
    if airmode == 2:
        sp = _desaturate(mix_axes((0, 1, 2, 3, 4, 5)), tz, lo, hi)
        return _desaturate(sp, yaw, lo, hi)
    sp = _desaturate(mix_axes((0, 1, 3, 4, 5)), tz, lo, hi, increase_only=True)
    sp = _desaturate(sp, roll, lo, hi)
    sp = _desaturate(sp, pitch, lo, hi)
    return mix_yaw(sp)


def _lpf2p(fs: float, fc: float) -> tuple[float, float, float, float, float] | None:
    """PX4's LowPassFilter2p coefficients (b0, b1, b2, a1, a2); None if disabled."""
    if fc <= 0 or fc >= fs / 2:
        return None
    fc = max(fc, fs * 0.001)
    ohm = math.tan(math.pi * fc / fs)
    c = 1 + 2 * math.cos(math.pi / 4) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return b0, 2 * b0, b0, 2 * (ohm * ohm - 1) / c, (1 - 2 * math.cos(math.pi / 4) * ohm
                                                     + ohm * ohm) / c


def _alpha(dt: float, fc: float) -> float:
    """AlphaFilter gain ``dt / (dt + 1/(2 pi fc))`` (1: no filtering, fc <= 0)."""
    if fc <= 0:
        return 1.0
    return dt / (dt + 1.0 / (2 * math.pi * fc))


def _constrain_xy(v0: list[ca.SX], v1: list[ca.SX], vmax: float) -> list[ca.SX]:
    """PX4's ControlMath::constrainXY: ``v0 + v1`` limited to ``vmax``, ``v0`` (the
    position P part) with priority."""
    s = [v0[0] + v1[0], v0[1] + v1[1]]
    n0sq = v0[0] ** 2 + v0[1] ** 2
    n1sq = v1[0] ** 2 + v1[1] ** 2
    n0 = ca.sqrt(ca.if_else(n0sq > 0, n0sq, 1.0))
    n1 = ca.sqrt(ca.if_else(n1sq > 0, n1sq, 1.0))
    u0 = [v0[0] / n0, v0[1] / n0]
    u1 = [v1[0] / n1, v1[1] / n1]
    m = u1[0] * v0[0] + u1[1] * v0[1]
    c = n0sq - vmax * vmax
    sc = -m + ca.sqrt(ca.fmax(m * m - c, 0.0))
    general = [v0[0] + u1[0] * sc, v0[1] + u1[1] * sc]
    dsq = (v1[0] - v0[0]) ** 2 + (v1[1] - v0[1]) ** 2
    out = []
    for i in range(2):
        val = ca.if_else(n0sq < 1e-6, u1[i] * vmax, general[i])
        val = ca.if_else(dsq < 1e-6, u0[i] * vmax, val)
        val = ca.if_else(n0sq >= vmax * vmax, u0[i] * vmax, val)
        out.append(ca.if_else(s[0] ** 2 + s[1] ** 2 <= vmax * vmax, s[i], val))
    return out


class _Checked:
    """Unsupported PX4 settings, refused with a clear message."""

    @staticmethod
    def check(P: PX4Params) -> None:
        bad = [n for n in ("MPC_VEL_LP", "MPC_VEL_NF_FRQ", "IMU_GYRO_NF0_FRQ",
                           "IMU_GYRO_NF1_FRQ") if getattr(P, n) > 0]
        if bad:
            raise ModelError(f"px4_closed_loop: filters {bad} are not modelled (set them to 0)")
        if int(P.SIH_VEHICLE_TYPE) != 0:
            raise ModelError("px4_closed_loop: SIH_VEHICLE_TYPE must be 0 (quadcopter), "
                             f"got {int(P.SIH_VEHICLE_TYPE)}")
        if int(P.MC_AIRMODE) not in (0, 1, 2):
            raise ModelError(f"px4_closed_loop: MC_AIRMODE {int(P.MC_AIRMODE)} unknown")


def px4_closed_loop(params: PX4Params, dt: float = 0.02, *, name: str = "px4_sih",
                    motor_saturation: bool = True) -> Model:
    """The closed loop PX4 cascade + SIH quadrotor as a discrete model (module docstring,
    docs/theory/px4.rst).

    Parameters
    ----------
    params : PX4Params
        PX4's parameters (e.g. :meth:`PX4Params.from_ulog`).
    dt : float
        The model's sample [s]: a multiple of SIH's step (:meth:`PX4Params.sih_step`).
    name : str
    motor_saturation : bool
        False: the allocator passes its demand on unchanged (no desaturation, no clip),
        as PX4's does whenever every demand lies in [0, 1]. The model to *learn* with when
        the motor limits bind: a trial that saturated linearised with the saturation has
        outputs pinned at their bound, which no setpoint change is predicted to move, and
        so mispredicts the plan that brings the demand back within the limits -- the
        regime that plan is constrained to, where both models agree.

    Returns
    -------
    Model
        States :data:`PX4_STATE_LABELS`; inputs ``v_<l>`` (offsets) and exogenous inputs
        ``ref_<l>`` (the nominal setpoint) for ``l`` in :data:`SETPOINT_LABELS`, PX4
        receiving ``ref + v``; outputs ``x, y, z, psi``; parameters
        :data:`PX4_PARAM_LABELS` (nominal: ``params``); signals :data:`PX4_SIGNAL_LABELS`.
    """
    P = params
    _Checked.check(P)
    T = P.sih_step()
    n_sub = int(round(dt / T))
    if n_sub < 1 or abs(n_sub * T - dt) > 1e-9:
        raise ValueRangeError(f"px4_closed_loop: dt = {dt} s must be a multiple of SIH's "
                              f"step {T} s")
    n_pos = max(1, n_sub // POS_PERIOD_STEPS)
    pos_steps = sorted({(i * n_sub) // n_pos for i in range(n_pos)})
    dt_pos = {k: ((pos_steps[(j + 1) % len(pos_steps)] - k) % n_sub or n_sub) * T
              for j, k in enumerate(pos_steps)}
    # PX4's dt of a position update is the time since the previous one
    dt_since = {k: dt_pos[pos_steps[j - 1]] for j, k in enumerate(pos_steps)}

    x = ca.SX.sym("x", len(PX4_STATE_LABELS))
    u = ca.SX.sym("v", len(SETPOINT_LABELS))
    w = ca.SX.sym("ref", len(SETPOINT_LABELS))
    p = ca.SX.sym("p", len(PX4_PARAM_LABELS))
    S = {lab: x[i] for i, lab in enumerate(PX4_STATE_LABELS)}
    par = {lab: p[i] for i, lab in enumerate(PX4_PARAM_LABELS)}
    sp = {lab: w[i] + u[i] for i, lab in enumerate(SETPOINT_LABELS)}

    # ---- constants
    g_sih = P.gravity()
    kp_pos = (P.MPC_XY_P, P.MPC_XY_P, P.MPC_Z_P)
    kp_vel = (P.MPC_XY_VEL_P_ACC, P.MPC_XY_VEL_P_ACC, P.MPC_Z_VEL_P_ACC)
    ki_vel = (P.MPC_XY_VEL_I_ACC, P.MPC_XY_VEL_I_ACC, P.MPC_Z_VEL_I_ACC)
    kd_vel = (P.MPC_XY_VEL_D_ACC, P.MPC_XY_VEL_D_ACC, P.MPC_Z_VEL_D_ACC)
    thr_min, thr_max = max(P.MPC_THR_MIN, 10e-4), P.MPC_THR_MAX
    tilt_max = math.radians(min(P.MPC_TILTMAX_AIR, 89.0))
    yaw_w = min(max(P.MC_YAW_WEIGHT, 0.0), 1.0)
    k_att = [P.MC_ROLL_P, P.MC_PITCH_P, P.MC_YAW_P / yaw_w if yaw_w > 1e-4 else P.MC_YAW_P]
    rate_max = [math.radians(P.MC_ROLLRATE_MAX), math.radians(P.MC_PITCHRATE_MAX),
                math.radians(P.MC_YAWRATE_MAX)]
    rk = (P.MC_ROLLRATE_K, P.MC_PITCHRATE_K, P.MC_YAWRATE_K)
    kp_r = [rk[0] * P.MC_ROLLRATE_P, rk[1] * P.MC_PITCHRATE_P, rk[2] * P.MC_YAWRATE_P]
    ki_r = [rk[0] * P.MC_ROLLRATE_I, rk[1] * P.MC_PITCHRATE_I, rk[2] * P.MC_YAWRATE_I]
    kd_r = [rk[0] * P.MC_ROLLRATE_D, rk[1] * P.MC_PITCHRATE_D, rk[2] * P.MC_YAWRATE_D]
    kff_r = [P.MC_ROLLRATE_FF, P.MC_PITCHRATE_FF, P.MC_YAWRATE_FF]
    int_lim = [P.MC_RR_INT_LIM, P.MC_PR_INT_LIM, P.MC_YR_INT_LIM]
    lpf = _lpf2p(1.0 / T, P.IMU_GYRO_CUTOFF)
    a_dgyro = _alpha(T, P.IMU_DGYRO_CUTOFF)
    tq_tau = 1.0 / (2 * math.pi * P.MC_YAW_TQ_CUTOFF) if P.MC_YAW_TQ_CUTOFF > 1e-7 else 0.0
    a_yaw = T / (T + tq_tau)
    mix = px4_allocation_matrix(P)
    airmode = int(P.MC_AIRMODE)
    hover = par["MPC_THR_HOVER"]
    mass, tmax, qmax = par["SIH_MASS"], par["SIH_T_MAX"], par["SIH_Q_MAX"]
    l_roll, l_pitch, kdv, kdw, t_tau = (par["SIH_L_ROLL"], par["SIH_L_PITCH"], par["SIH_KDV"],
                                        par["SIH_KDW"], par["SIH_T_TAU"])
    J = ca.SX.zeros(3, 3)
    J[0, 0], J[1, 1], J[2, 2] = par["SIH_IXX"], par["SIH_IYY"], par["SIH_IZZ"]
    J[0, 1] = J[1, 0] = P.SIH_IXY
    J[0, 2] = J[2, 0] = P.SIH_IXZ
    J[1, 2] = J[2, 1] = P.SIH_IYZ
    diag_inertia = P.SIH_IXY == P.SIH_IXZ == P.SIH_IYZ == 0.0
    Jinv = None if diag_inertia else ca.inv(J)

    # ---- running values
    pos = [S["x"], S["y"], S["z"]]
    vel = [S["dx"], S["dy"], S["dz"]]
    quat = _euler_quat(S["phi"], S["theta"], S["psi"])
    rate = [S["p"], S["q"], S["r"]]
    mot = [S["u1"], S["u2"], S["u3"], S["u4"]]
    glp = [[S["gyro_lp1_p"], S["gyro_lp2_p"]], [S["gyro_lp1_q"], S["gyro_lp2_q"]],
           [S["gyro_lp1_r"], S["gyro_lp2_r"]]]
    gprev = [S["gyro_prev_p"], S["gyro_prev_q"], S["gyro_prev_r"]]
    dgyro = [S["dgyro_p"], S["dgyro_q"], S["dgyro_r"]]
    rint = [S["rate_int_p"], S["rate_int_q"], S["rate_int_r"]]
    yaw_lp = S["yaw_torque_lp"]
    vint = [S["vel_int_x"], S["vel_int_y"], S["vel_int_z"]]
    vprev = [S["vel_prev_x"], S["vel_prev_y"], S["vel_prev_z"]]
    vder = [S["vel_deriv_x"], S["vel_deriv_y"], S["vel_deriv_z"]]
    sig: dict[str, ca.SX] = {}

    thr_sp: list[ca.SX] = []
    for k in range(n_sub):
        first = k == 0
        # ================= position and velocity control (PositionControl::update)
        if k in pos_steps:
            dtp = dt_since[k]
            # position P + feed-forward, velocity limits
            vsp_pos = [(sp[lab] - pos[i]) * kp_pos[i] for i, lab in enumerate(("x", "y", "z"))]
            vff = [sp["vx"], sp["vy"], sp["vz"]]
            vxy = _constrain_xy(vsp_pos[:2], vff[:2], P.MPC_XY_VEL_MAX)
            vsp = [vxy[0], vxy[1], _clamp(vsp_pos[2] + vff[2], -P.MPC_Z_VEL_MAX_UP,
                                          P.MPC_Z_VEL_MAX_DN)]
            # velocity derivative for the D term (MPC_VELD_LP on the difference quotient)
            a_vd = _alpha(dtp, P.MPC_VELD_LP)
            vder = [vder[i] + a_vd * ((vel[i] - vprev[i]) / dtp - vder[i]) for i in range(3)]
            vprev = list(vel)
            # velocity PID
            vint[2] = _clamp(vint[2], -G_PX4, G_PX4)
            verr = [vsp[i] - vel[i] for i in range(3)]
            acc = [sp[lab] + verr[i] * kp_vel[i] + vint[i] - vder[i] * kd_vel[i]
                   for i, lab in enumerate(("ax", "ay", "az"))]
            # thrust vector (_accelerationControl)
            zc = G_PX4 - (0.0 if P.MPC_ACC_DECOUPLE else acc[2])   # -z_specific_force
            hx, hy = -acc[0], -acc[1]
            nsq = hx * hx + hy * hy
            norm = ca.sqrt(nsq + zc * zc)
            limited = ca.logic_or(zc <= 0, nsq > (zc * math.tan(tilt_max)) ** 2)
            nh = ca.sqrt(ca.if_else(nsq > 1e-12, nsq, 1.0))
            ux = ca.if_else(nsq > 1e-12, hx / nh, 1.0)
            uy = ca.if_else(nsq > 1e-12, hy / nh, 0.0)
            bz = [ca.if_else(limited, math.sin(tilt_max) * ux, hx / norm),
                  ca.if_else(limited, math.sin(tilt_max) * uy, hy / norm),
                  ca.if_else(limited, math.cos(tilt_max), zc / norm)]
            thrust_ned_z = acc[2] * (hover / G_PX4) - hover
            collective = ca.fmin(thrust_ned_z / bz[2], -thr_min)
            thr = [bz[i] * collective for i in range(3)]
            # vertical anti-windup
            freeze = ca.logic_or(ca.logic_and(thr[2] >= -thr_min, verr[2] >= 0),
                                 ca.logic_and(thr[2] <= -thr_max, verr[2] <= 0))
            ierr = [verr[0], verr[1], ca.if_else(freeze, 0.0, verr[2])]
            # vertical priority with horizontal margin, horizontal saturation
            xy_sq = thr[0] ** 2 + thr[1] ** 2
            alloc_sq = ca.fmin(xy_sq, P.MPC_THR_XY_MARG ** 2)
            thr[2] = ca.fmax(thr[2], -ca.sqrt(ca.fmax(thr_max ** 2 - alloc_sq, 0.0)))
            max_xy_sq = thr_max ** 2 - thr[2] ** 2
            max_xy = ca.sqrt(ca.fmax(max_xy_sq, 0.0))
            xy_n = ca.sqrt(ca.if_else(xy_sq > 0, xy_sq, 1.0))
            sat_xy = xy_sq > ca.fmax(max_xy_sq, 0.0)
            thr[0] = ca.if_else(sat_xy, thr[0] / xy_n * max_xy, thr[0])
            thr[1] = ca.if_else(sat_xy, thr[1] / xy_n * max_xy, thr[1])
            # horizontal tracking anti-windup
            prod = [thr[0] * (G_PX4 / hover), thr[1] * (G_PX4 / hover)]
            arw = acc[0] ** 2 + acc[1] ** 2 > prod[0] ** 2 + prod[1] ** 2
            k_arw = 2.0 / kp_vel[0]
            for i in range(2):
                ierr[i] = ca.if_else(arw, ierr[i] - k_arw * (acc[i] - prod[i]), ierr[i])
            vint = [vint[i] + ierr[i] * ki_vel[i] * dtp for i in range(3)]
            thr_sp = thr
            # attitude setpoint (thrustToAttitude / bodyzToAttitude)
            tn = ca.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2)
            zd = [-thr[i] / tn for i in range(3)]
            yc = [-ca.sin(sp["yaw"]), ca.cos(sp["yaw"]), ca.SX(0.0)]
            bx = [yc[1] * zd[2] - yc[2] * zd[1], yc[2] * zd[0] - yc[0] * zd[2],
                  yc[0] * zd[1] - yc[1] * zd[0]]
            bx = [ca.if_else(zd[2] < 0, -b, b) for b in bx]
            bxn = ca.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
            bx = [b / bxn for b in bx]
            by = [zd[1] * bx[2] - zd[2] * bx[1], zd[2] * bx[0] - zd[0] * bx[2],
                  zd[0] * bx[1] - zd[1] * bx[0]]
            Rd = [[bx[i], by[i], zd[i]] for i in range(3)]
            if first:
                sig.update({f"vel_sp_{a}": vsp[i] for i, a in enumerate("xyz")})
                sig.update({f"acc_sp_{a}": acc[i] for i, a in enumerate("xyz")})
                sig.update({f"thr_sp_{a}": thr[i] for i, a in enumerate("xyz")})
                sig["thrust_sp"] = tn
                sig["cos_tilt"] = zd[2]
                hsq = zd[0] ** 2 + zd[1] ** 2
                sig["tilt"] = ca.if_else(hsq > 1e-14, ca.atan2(
                    ca.sqrt(ca.if_else(hsq > 1e-14, hsq, 1.0)), zd[2]), 0.0)

        # ================= gyro filtering (VehicleAngularVelocity)
        rate_f = []
        for i in range(3):
            if lpf is None:
                out = rate[i]
            else:
                b0, b1, b2, a1, a2 = lpf
                d0 = rate[i] - glp[i][0] * a1 - glp[i][1] * a2
                out = d0 * b0 + glp[i][0] * b1 + glp[i][1] * b2
                glp[i] = [d0, glp[i][0]]
            dgyro[i] = dgyro[i] + a_dgyro * ((out - gprev[i]) / T - dgyro[i])
            gprev[i] = out
            rate_f.append(out)

        # ================= attitude control (AttitudeControl::update)
        R = _qdcm(quat)
        ez = [R[0][2], R[1][2], R[2][2]]
        ezd = [Rd[0][2], Rd[1][2], Rd[2][2]]
        cr = [ez[1] * ezd[2] - ez[2] * ezd[1], ez[2] * ezd[0] - ez[0] * ezd[2],
              ez[0] * ezd[1] - ez[1] * ezd[0]]
        q_tilt = [1 + ez[0] * ezd[0] + ez[1] * ezd[1] + ez[2] * ezd[2], cr[0], cr[1], cr[2]]
        qn = ca.sqrt(sum(c * c for c in q_tilt))
        q_red = _qmul([c / qn for c in q_tilt], quat)
        Rr = _qdcm(q_red)
        # yaw between the reduced and the full setpoint: R_red' R_d = Rz(alpha)
        c_a = sum(Rr[j][0] * Rd[j][0] for j in range(3))
        s_a = sum(Rr[j][1] * Rd[j][0] for j in range(3))
        half = ca.atan2(s_a, c_a) / 2
        qd = _qmul(q_red, [ca.cos(yaw_w * half), ca.SX(0.0), ca.SX(0.0), ca.sin(yaw_w * half)])
        qe = _qmul(_qconj(quat), qd)
        sgn = ca.if_else(qe[0] < 0, -1.0, 1.0)
        rate_sp = [_clamp(2 * sgn * qe[i + 1] * k_att[i], -rate_max[i], rate_max[i])
                   for i in range(3)]

        # ================= rate control (RateControl::update)
        torque = []
        for i in range(3):
            err = rate_sp[i] - rate_f[i]
            torque.append(kp_r[i] * err + rint[i] - kd_r[i] * dgyro[i] + kff_r[i] * rate_sp[i])
            ifac = ca.fmax(0.0, 1 - (err / math.radians(400.0)) ** 2)
            rint[i] = _clamp(rint[i] + ifac * ki_r[i] * err * T, -int_lim[i], int_lim[i])
        yaw_lp = yaw_lp + a_yaw * (torque[2] - yaw_lp)
        torque[2] = yaw_lp

        # ================= control allocation
        thrust_body_z = -ca.sqrt(thr_sp[0] ** 2 + thr_sp[1] ** 2 + thr_sp[2] ** 2)
        md = allocation_demand(mix, torque, thrust_body_z)
        m = _allocate(mix, torque, thrust_body_z, airmode) if motor_saturation else md
        if first:
            sig.update({f"m{i + 1}": m[i] for i in range(4)})
            sig.update({f"md{i + 1}": md[i] for i in range(4)})
            sig.update({f"rate_sp_{a}": rate_sp[i] for i, a in enumerate("pqr")})
            sig.update({f"torque_sp_{a}": torque[i] for i, a in enumerate("pqr")})
            esq = R[0][2] ** 2 + R[1][2] ** 2
            sig["tilt_att"] = ca.if_else(esq > 1e-14, ca.atan2(
                ca.sqrt(ca.if_else(esq > 1e-14, esq, 1.0)), R[2][2]), 0.0)

        # ================= SIH step (read_motors, forces, equations_of_motion)
        mot = [mot[i] + T / t_tau * ((_clamp(m[i], 0.0, 1.0) if motor_saturation else m[i])
                                     - mot[i]) for i in range(4)]
        thrust = tmax * (mot[0] + mot[1] + mot[2] + mot[3])
        Mt = [l_roll * tmax * (-mot[0] + mot[1] + mot[2] - mot[3]),
              l_pitch * tmax * (mot[0] - mot[1] + mot[2] - mot[3]),
              qmax * (mot[0] + mot[1] - mot[2] - mot[3])]
        acc_w = [(-kdv * vel[i] - R[i][2] * thrust) / mass + (g_sih if i == 2 else 0.0)
                 for i in range(3)]
        vel_new = [vel[i] + acc_w[i] * T for i in range(3)]
        pos = [pos[i] + (vel[i] + vel_new[i]) * 0.5 * T for i in range(3)]
        vel = vel_new
        dq = _rotvec_quat([rate[i] * T for i in range(3)])
        quat_new = _qmul(quat, dq)
        wv = ca.vertcat(*rate)
        Iw = ca.mtimes(J, wv)
        rhs = ca.vertcat(*Mt) - kdw * wv - ca.cross(wv, Iw)
        wdot = ca.vertcat(rhs[0] / J[0, 0], rhs[1] / J[1, 1], rhs[2] / J[2, 2]) \
            if Jinv is None else ca.mtimes(Jinv, rhs)
        rate = [_clamp(rate[i] + wdot[i] * T, -6 * math.pi, 6 * math.pi) for i in range(3)]
        quat = quat_new

    eul = _quat_euler(quat, S["psi"])
    x_next = ca.vertcat(*pos, *vel, *eul, *rate, *mot, *glp[0], *glp[1], *glp[2], *gprev,
                        *dgyro, *rint, yaw_lp, *vint, *vprev, *vder)
    sig.update({f"sp_{lab}": sp[lab] for lab in SETPOINT_LABELS})
    signals = {lab: sig[lab] for lab in PX4_SIGNAL_LABELS}
    y = ca.vertcat(S["x"], S["y"], S["z"], S["psi"])
    model = Model(x, u, x_next, y, dt=dt, w=w, p=p, p_values=P.param_values(),
                  state_labels=PX4_STATE_LABELS,
                  input_labels=tuple(f"v_{lab}" for lab in SETPOINT_LABELS),
                  exog_labels=tuple(f"ref_{lab}" for lab in SETPOINT_LABELS),
                  output_labels=("x", "y", "z", "psi"), param_labels=PX4_PARAM_LABELS,
                  signals=signals, name=name)
    # the per-sample Jacobian has ~2.6e5 instructions: compiled C took 5 min to build and
    # linearised N = 1500 no faster than the interpreter (2.8 vs 2.5 s), so interpreted by
    # default (set model.codegen = True for the 6x faster compiled simulation)
    model.codegen = False
    return model


def px4_initial_state(
    params: PX4Params,
    *,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    velocity: Sequence[float] = (0.0, 0.0, 0.0),
    euler: Sequence[float] = (0.0, 0.0, 0.0),
    rates: Sequence[float] = (0.0, 0.0, 0.0),
    motors: Sequence[float] | float | None = None,
    vel_int: Sequence[float] | None = None,
    rate_int: Sequence[float] = (0.0, 0.0, 0.0),
    yaw_torque: float = 0.0,
) -> np.ndarray:
    """A state vector (:data:`PX4_STATE_LABELS`) from the physical state, the filters at
    their steady state for constant rates (gyro low-pass delay elements
    ``r / (1 + a1 + a2)``, last filtered rate ``r``, angular acceleration 0), the last
    velocity = ``velocity``, its derivative 0.

    ``motors`` default to :meth:`PX4Params.hover_thrust` each; ``vel_int`` defaults to
    ``(0, 0, g (1 - hover_thrust / MPC_THR_HOVER))``, the integrator that makes PX4's
    collective equal SIH's hover thrust (see :func:`px4_hover_state`).
    """
    P = params
    x = dict.fromkeys(PX4_STATE_LABELS, 0.0)
    for labs, vals in ((("x", "y", "z"), position), (("dx", "dy", "dz"), velocity),
                       (("phi", "theta", "psi"), euler), (("p", "q", "r"), rates),
                       (("vel_prev_x", "vel_prev_y", "vel_prev_z"), velocity),
                       (("rate_int_p", "rate_int_q", "rate_int_r"), rate_int)):
        vals = [float(v) for v in vals]
        if len(vals) != 3:
            raise ValueRangeError(f"px4_initial_state: {labs} need 3 values, got {len(vals)}")
        x.update(zip(labs, vals, strict=True))
    th = P.hover_thrust()
    if motors is None:
        mv = [th] * 4
    elif isinstance(motors, int | float):
        mv = [float(motors)] * 4
    else:
        mv = [float(v) for v in motors]
    if len(mv) != 4:
        raise ValueRangeError(f"px4_initial_state: motors need 4 values, got {len(mv)}")
    x.update({f"u{i + 1}": mv[i] for i in range(4)})
    vi = [0.0, 0.0, G_PX4 * (1.0 - th / P.MPC_THR_HOVER)] if vel_int is None else \
        [float(v) for v in vel_int]
    x.update(zip(("vel_int_x", "vel_int_y", "vel_int_z"), vi, strict=True))
    lpf = _lpf2p(1.0 / P.sih_step(), P.IMU_GYRO_CUTOFF)
    for a, r in zip("pqr", rates, strict=True):
        d = float(r) / (1.0 + lpf[3] + lpf[4]) if lpf is not None else 0.0
        x[f"gyro_lp1_{a}"] = x[f"gyro_lp2_{a}"] = d
        x[f"gyro_prev_{a}"] = float(r)
    x["yaw_torque_lp"] = float(yaw_torque)
    return np.array([x[k] for k in PX4_STATE_LABELS])


def px4_hover_state(params: PX4Params, position: Sequence[float] = (0.0, 0.0, -3.0),
                    yaw: float = 0.0) -> np.ndarray:
    """The hover equilibrium at ``position`` with heading ``yaw`` for the setpoint
    ``(position, 0, 0, yaw)``: motors at SIH's hover thrust ``m g / (4 SIH_T_MAX)`` and the
    vertical velocity integrator at ``g (1 - m g / (4 SIH_T_MAX) / MPC_THR_HOVER)``
    (PX4's collective ``MPC_THR_HOVER (1 - i_z / g)`` then equals SIH's hover thrust; with
    ``i_z = 0`` instead the integrator removes this offset)."""
    return px4_initial_state(params, position=position, euler=(0.0, 0.0, yaw))
