"""The recorded signals of a run: the name, unit and shape of each, in one table every writer reads.

A run records one row per control tick (sample k holds the state at t_k = k dt and the torque held
over [t_k, t_k+1)).  The simulation allocates its recording from :data:`RUN_SIGNALS`, the npz, the
MCAP channels and the Rerun plots take their names and units from here, and a controller adds its
own signals as ``ctrl_<name>`` (:func:`controller_signals`).

=====================  =====================  ==========  ===============================================
name                   unit                   shape       what
=====================  =====================  ==========  ===============================================
``q_des_rad``          rad                    (N, n)      reference angle q_d
``dq_des_rad_s``       rad/s                  (N, n)      reference velocity
``ddq_des_rad_s2``     rad/s^2                (N, n)      reference acceleration
``disturbance_nm``     N m                    (N, n)      external joint torque d(t) (bypasses the motors)
``tip_des_m``          m                      (N, 3)      tool point of q_d (world frame)
``q_rad``              rad                    (N, n)      joint angle of the plant (true, before noise)
``dq_rad_s``           rad/s                  (N, n)      joint velocity of the plant
``tau_cmd_nm``         N m                    (N, n)      commanded torque, saturated to the motor limits
``tau_applied_nm``     N m                    (N, n)      torque the motors deliver (input gain applied)
``tip_m``              m                      (N, 3)      tool site of the plant (world frame)
``body_pos_m``         m                      (N, nb, 3)  world position of every body but the world
``body_quat_wxyz``     1                      (N, nb, 4)  world orientation, unit quaternion w, x, y, z
=====================  =====================  ==========  ===============================================

Derived (computed by a reader, not recorded): ``e_rad`` = q - q_d and ``de_rad_s`` = dq - dq_d.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Signal:
    """One recorded signal: ``per`` says what its trailing axes are."""
    name: str
    unit: str
    per: Literal["joint", "xyz", "body_xyz", "body_quat"]
    doc: str

    def shape(self, n_steps: int, n_joints: int, n_bodies: int) -> tuple[int, ...]:
        """The recorded array's shape for a run of ``n_steps`` ticks."""
        return {"joint": (n_steps, n_joints), "xyz": (n_steps, 3), "body_xyz": (n_steps, n_bodies, 3),
                "body_quat": (n_steps, n_bodies, 4)}[self.per]


#: what the reference and the case fix before the run starts
REFERENCE = (
    Signal("q_des_rad", "rad", "joint", "reference angle q_d"),
    Signal("dq_des_rad_s", "rad/s", "joint", "reference velocity"),
    Signal("ddq_des_rad_s2", "rad/s^2", "joint", "reference acceleration"),
    Signal("disturbance_nm", "N m", "joint", "external joint torque d(t)"),
    Signal("tip_des_m", "m", "xyz", "tool point of q_d, world frame"),
)
#: what the tick records from the plant and the actuators
MEASURED = (
    Signal("q_rad", "rad", "joint", "joint angle of the plant (before encoder noise)"),
    Signal("dq_rad_s", "rad/s", "joint", "joint velocity of the plant"),
    Signal("tau_cmd_nm", "N m", "joint", "commanded torque, saturated to the motor limits"),
    Signal("tau_applied_nm", "N m", "joint", "torque the motors deliver (input gain applied)"),
    Signal("tip_m", "m", "xyz", "tool site of the plant, world frame"),
    Signal("body_pos_m", "m", "body_xyz", "world position of every body but the world"),
    Signal("body_quat_wxyz", "1 (unit quaternion w, x, y, z)", "body_quat", "world orientation of every body"),
)
#: what a reader derives from the record
DERIVED = (
    Signal("e_rad", "rad", "joint", "tracking error e = q - q_d"),
    Signal("de_rad_s", "rad/s", "joint", "velocity error de = dq - dq_d"),
)
RUN_SIGNALS = REFERENCE + MEASURED
CONTROLLER_PREFIX = "ctrl_"
UNITS: dict[str, str] = {s.name: s.unit for s in RUN_SIGNALS + DERIVED}


def controller_signals(signal_units: dict[str, str]) -> tuple[Signal, ...]:
    """A controller's signals (its ``SIGNAL_UNITS``, in order) as recorded ``ctrl_<name>`` signals."""
    return tuple(Signal(CONTROLLER_PREFIX + name, unit, "joint", f"controller signal {name}")
                 for name, unit in signal_units.items())


def units(names, controller_units: dict[str, str]) -> dict[str, str]:
    """The unit of each of ``names`` (run, derived or ``ctrl_`` signals of that controller)."""
    table = UNITS | {s.name: s.unit for s in controller_signals(controller_units)}
    return {name: table[name] for name in names}
