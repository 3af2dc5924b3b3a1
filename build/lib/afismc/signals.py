"""The recorded signals of a run: the name, unit and shape of each, in one table every layer reads.

A run records one row per control tick (sample k holds the state at t_k = k dt and the torque held
over [t_k, t_k+1)).  The simulation allocates its recording from :data:`MEASURED` (the fields of
:class:`afismc.sim.kernel.Recording`, in order), the case fixes :data:`REFERENCE` before the run,
and the npz, the MCAP channels, the Rerun plots, the PNG figures and the metrics take names and
units from here.  A controller adds its own signals as ``ctrl_<name>`` (:func:`controller_signals`);
the names the built-in laws share are :data:`CONTROLLER_SIGNALS`.  No other module writes a signal
name as a string: it uses the constants below (``tests/test_api.py`` fails on a literal).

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

# --- the names (each is its own unit-suffixed value) ---------------------------------------------
Q_DES_RAD = "q_des_rad"
DQ_DES_RAD_S = "dq_des_rad_s"
DDQ_DES_RAD_S2 = "ddq_des_rad_s2"
DISTURBANCE_NM = "disturbance_nm"
TIP_DES_M = "tip_des_m"
Q_RAD = "q_rad"
DQ_RAD_S = "dq_rad_s"
TAU_CMD_NM = "tau_cmd_nm"
TAU_APPLIED_NM = "tau_applied_nm"
TIP_M = "tip_m"
BODY_POS_M = "body_pos_m"
BODY_QUAT_WXYZ = "body_quat_wxyz"
E_RAD = "e_rad"
DE_RAD_S = "de_rad_s"

#: the controller signals the built-in laws share, by their name in the law (units are the law's:
#: a gain's unit depends on what it multiplies); recorded as ``ctrl_<name>``
S = "s"                                   # sliding variable (eqs. 3.52, 3.53, 3.59), rad/s
TAU_NOMINAL = "tau_nominal"               # tau_0, N m
TAU_SWITCHING = "tau_switching"           # tau_1, N m
KP = "kp"                                 # the (scheduled) proportional gain
KI = "ki"                                 # the (scheduled) integral gain
PHI = "phi"                               # boundary-layer width, rad/s
CONTROLLER_SIGNALS = (S, TAU_NOMINAL, TAU_SWITCHING, KP, KI, PHI)
CONTROLLER_PREFIX = "ctrl_"


def ctrl(name: str) -> str:
    """The recorded name of controller signal ``name``: ``ctrl_<name>``."""
    return CONTROLLER_PREFIX + name


def is_ctrl(recorded: str) -> bool:
    """Whether recorded signal ``recorded`` is a controller's (``ctrl_<name>``)."""
    return recorded.startswith(CONTROLLER_PREFIX)


def law_name(recorded: str) -> str:
    """The law's own name of recorded controller signal ``ctrl_<name>``: ``name``."""
    return recorded[len(CONTROLLER_PREFIX):]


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
    Signal(Q_DES_RAD, "rad", "joint", "reference angle q_d"),
    Signal(DQ_DES_RAD_S, "rad/s", "joint", "reference velocity"),
    Signal(DDQ_DES_RAD_S2, "rad/s^2", "joint", "reference acceleration"),
    Signal(DISTURBANCE_NM, "N m", "joint", "external joint torque d(t)"),
    Signal(TIP_DES_M, "m", "xyz", "tool point of q_d, world frame"),
)
#: what the tick records from the plant and the actuators
MEASURED = (
    Signal(Q_RAD, "rad", "joint", "joint angle of the plant (before encoder noise)"),
    Signal(DQ_RAD_S, "rad/s", "joint", "joint velocity of the plant"),
    Signal(TAU_CMD_NM, "N m", "joint", "commanded torque, saturated to the motor limits"),
    Signal(TAU_APPLIED_NM, "N m", "joint", "torque the motors deliver (input gain applied)"),
    Signal(TIP_M, "m", "xyz", "tool site of the plant, world frame"),
    Signal(BODY_POS_M, "m", "body_xyz", "world position of every body but the world"),
    Signal(BODY_QUAT_WXYZ, "1 (unit quaternion w, x, y, z)", "body_quat", "world orientation of every body"),
)
#: what a reader derives from the record
DERIVED = (
    Signal(E_RAD, "rad", "joint", "tracking error e = q - q_d"),
    Signal(DE_RAD_S, "rad/s", "joint", "velocity error de = dq - dq_d"),
)
RUN_SIGNALS = REFERENCE + MEASURED
UNITS: dict[str, str] = {s.name: s.unit for s in RUN_SIGNALS + DERIVED}


def controller_signals(signal_units: dict[str, str]) -> tuple[Signal, ...]:
    """A controller's signals (its ``SIGNAL_UNITS``, in order) as recorded ``ctrl_<name>`` signals."""
    return tuple(Signal(ctrl(name), unit, "joint", f"controller signal {name}")
                 for name, unit in signal_units.items())


def units(names, controller_units: dict[str, str]) -> dict[str, str]:
    """The unit of each of ``names`` (run, derived or ``ctrl_`` signals of that controller)."""
    table = UNITS | {s.name: s.unit for s in controller_signals(controller_units)}
    return {name: table[name] for name in names}
