"""A robot as data: its MJCF, joint and motor names, links, tool site, beliefs and kinematics.

A :class:`Robot` is everything the package knows of one arm, in one record; the true plant
(:mod:`afismc.sim.plant`) and the beliefs are built from it.  A registered robot (planar3,
puma560) is one module of this package plus its MJCF under the top-level ``models/``; any other
serial arm is read from its MJCF alone (:func:`robot_from_mjcf`): its hinge and slide joints in
the file's order, the motor that drives each, the moving bodies, and an optional tool site.

The MJCF is edited only through ``MjSpec`` (:func:`build_spec`): link mass and inertia scales,
joint friction and armature, welded joints (each removed, its body fixed at the given angle, its
motor removed), timestep and integrator; MuJoCo's autoreset is always switched off.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from afismc.config import per_joint
from afismc.errors import ConfigError
from afismc.robots.mjc import callbacks_off
from afismc.robots.mjcf_files import package_file
from afismc.shipped import models_dir

#: where the registered robots' MJCF files are (the project's top-level models/, inside the package
#: when installed from a wheel: :func:`afismc.shipped.models_dir`)
MODELS_DIR = models_dir()

_INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


@dataclass(frozen=True)
class Robot:
    """One arm.  ``beliefs`` maps a belief name to ``make(weld, weld_rad) -> Belief`` (the robot's
    analytic models; ``"mujoco"`` is every robot's, see :mod:`afismc.robots.mujoco_belief`);
    ``tool_position``, if the robot has a closed-form forward kinematics, is
    ``make(weld, weld_rad) -> (q rad (N, n) -> tool point world m (N, 3))``: the oracle of its
    MuJoCo kinematics, never another arm's."""
    name: str
    mjcf_path: Path
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    #: the body each joint moves, in joint order (the links whose mass and inertia scale)
    links: tuple[str, ...]
    site: str | None
    beliefs: Mapping[str, Callable] = field(default_factory=dict)
    tool_position: Callable | None = None
    #: the belief a case gets when it names none
    default_belief: str = "mujoco"
    #: how the file becomes the simulated arm (:data:`CONVERSIONS`): ``"file"`` as written,
    #: ``"torque"`` its servos made torque motors, ``"urdf"`` a URDF given motors
    convert: str = "file"


#: the ways a user's file becomes an arm of torque motors (:func:`parsed`)
CONVERSIONS = ("file", "torque", "urdf")


@functools.lru_cache(maxsize=64)
def parsed(path: str, convert: str = "file") -> mujoco.MjSpec:
    """The file parsed and converted (:data:`CONVERSIONS`), never edited after (:func:`build_spec`
    edits copies): ``"file"`` as written; ``"torque"`` with :func:`servos_to_motors`; ``"urdf"``
    read by MuJoCo's URDF parser and given :func:`urdf_motors`."""
    kind = "URDF" if convert == "urdf" else "MJCF"
    try:
        spec = mujoco.MjSpec.from_file(path)
        if convert == "urdf":
            spec.compiler.fusestatic = False     # keep every link a body (a tool_site names one)
            for mesh in spec.meshes:             # package://<package>/... as ROS resolves it
                if mesh.file.startswith("package:/"):
                    mesh.file = str(package_file(mesh.file, Path(path)))
            spec = urdf_motors(spec, path)
        elif convert == "torque":
            spec = servos_to_motors(spec, path)
    except ConfigError:
        raise                                    # the conversion's own refusal, naming the element
    except (ValueError, OSError) as exc:
        raise ConfigError(f"{path}: MuJoCo cannot read this {kind}: {exc}") from None
    return spec


def servos_to_motors(spec: mujoco.MjSpec, where: str) -> mujoco.MjSpec:
    """``plant.actuators = "torque"``: every actuator that is not already a torque motor
    (:func:`not_a_torque_motor`), a position or velocity servo as Menagerie's arms ship them,
    becomes one: gain 1, no bias, no activation dynamics (a servo's ``timeconst`` filters its set
    point, not a motor's torque), gear 1, ``ctrlrange`` = the joint torque limit, N m.  The limit
    is the actuator's own ``forcerange`` times its gear, else its joint's ``actuatorfrcrange``;
    an actuator with neither is refused, naming it (a servo's ``ctrlrange`` is a position in rad,
    never a torque).  A keyframe's ``ctrl`` (servo set points) is zeroed.  Nothing else changes."""
    model = spec.copy().compile()
    changed = False
    for a, act in enumerate(spec.actuators):
        if not not_a_torque_motor(model, a):
            continue
        name = act.name or f"actuator {a}"
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ConfigError(f"{where}: actuator {name!r} does not drive a joint; plant.actuators = 'torque' "
                              "converts joint servos only")
        j = int(model.actuator_trnid[a, 0])
        gear = abs(float(model.actuator_gear[a, 0]))
        lo, hi = (float(x) for x in model.actuator_forcerange[a])
        if model.actuator_forcelimited[a] and hi > 0:
            if lo != -hi:
                raise ConfigError(f"{where}: actuator {name!r} has the lopsided forcerange [{lo!r}, {hi!r}]; "
                                  "plant.actuators = 'torque' needs a symmetric torque limit")
            limit = gear * hi
        elif model.jnt_actfrclimited[j] and float(model.jnt_actfrcrange[j, 1]) > 0:
            lo, hi = (float(x) for x in model.jnt_actfrcrange[j])
            if lo != -hi:
                raise ConfigError(f"{where}: the joint of actuator {name!r} has the lopsided actuatorfrcrange "
                                  f"[{lo!r}, {hi!r}]; plant.actuators = 'torque' needs a symmetric torque limit")
            limit = hi
        else:
            raise ConfigError(f"{where}: actuator {name!r} is not a torque motor ({not_a_torque_motor(model, a)}) "
                              "and has no forcerange: plant.actuators = 'torque' takes its torque limit (N m) "
                              "from the actuator's forcerange or its joint's actuatorfrcrange; give it one")
        act.gaintype, act.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_NONE
        act.gainprm = np.r_[1.0, np.zeros(len(act.gainprm) - 1)]
        act.biasprm = np.zeros(len(act.biasprm))
        act.dyntype, act.dynprm = mujoco.mjtDyn.mjDYN_NONE, np.zeros(len(act.dynprm))
        act.gear = np.r_[1.0, np.zeros(5)]
        act.ctrlrange, act.ctrllimited = [-limit, limit], mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
        changed = True
    if changed:
        for key in spec.keys:                    # servo set points (rad), not torques
            key.ctrl = np.zeros(len(key.ctrl))
    return spec


def urdf_motors(spec: mujoco.MjSpec, where: str) -> mujoco.MjSpec:
    """``plant.urdf``: a torque motor per hinge or slide joint, named as the joint, ``ctrlrange``
    its URDF ``<limit effort>`` (N m or N; MuJoCo's URDF parser keeps it as the joint's
    ``actuatorfrcrange``), refused naming the joint when it has none; no contact between the two
    links of a joint (URDF's convention, which MuJoCo's parent filter misses where the parent is
    a base welded to the world: UR3's shoulder locked on its base); a site at every link's
    origin, named as the link (``plant.tool_site`` names one); the timestep 1 ms (a URDF names
    none, and MuJoCo's 2 ms default does not divide the default control period; ``plant.timestep_s``
    sets another)."""
    model = spec.copy().compile()
    if model.nu:
        raise ConfigError(f"{where}: this URDF already has actuators (a <mujoco> extension); give it as "
                          "plant.mjcf after converting it, or remove them")
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue                             # robot_from_mjcf refuses it, naming it
        lo, hi = (float(x) for x in model.jnt_actfrcrange[j])
        if not model.jnt_actfrclimited[j] or not hi > 0 or lo != -hi:
            raise ConfigError(f"{where}: joint {name!r} has no effort limit (<limit effort=...> > 0): plant.urdf "
                              "drives each joint by a torque motor at its effort limit (N m)")
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[lo, hi], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    for body in list(spec.bodies)[1:]:
        if body.name:
            body.add_site(name=body.name)
        parent = body.parent
        if body.name and parent is not None and parent.name and parent.name != "world" and len(body.joints):
            # a joint's two links never collide (URDF's convention; MuJoCo filters a parent only
            # when it moves, so a link on a base welded to the world would rub on it)
            spec.add_exclude(bodyname1=parent.name, bodyname2=body.name)
    spec.option.timestep = 0.001
    return spec


@callbacks_off()
def robot_from_mjcf(path: str | Path, tool_site: str | None = None, actuators: str = "file",
                    key: str = "plant.mjcf") -> Robot:
    """Any serial arm from its MJCF (or, with ``key = "plant.urdf"``, its URDF): every hinge or
    slide joint (in the file's order) with the one motor that drives it, the body it moves, and
    ``tool_site`` if named; ``actuators = "torque"`` converts servos first (:func:`servos_to_motors`).
    Refused, naming the element: a free or ball joint, a joint no actuator drives, an actuator on
    no joint or on a joint another actuator drives, a model MuJoCo cannot compile, a tool site it
    lacks."""
    path = Path(path).resolve()
    where = str(path)
    if not path.is_file():
        raise ConfigError(f"{key}: no such file {where}")
    urdf = _is_urdf(path)
    if urdf and key not in ("plant.urdf", "plant.mjcf"):      # (belief_model.mjcf: MJCF only)
        raise ConfigError(f"{key} = {where}: a URDF (its root element is <robot>); allowed: an MJCF (MuJoCo writes "
                          "one from the URDF: mujoco.mj_saveLastXML('arm.xml', mujoco.MjModel.from_xml_path(path)))")
    if urdf != (key == "plant.urdf"):
        raise ConfigError(f"{key} = {where}: " + ("a URDF (its root element is <robot>); allowed: plant.urdf = "
                                                   "this file" if urdf else "not a URDF (no <robot> root element); "
                                                   "allowed: plant.mjcf = this file"))
    if actuators not in ("file", "torque"):
        raise ConfigError(f"plant.actuators = {actuators!r}; allowed: 'file', 'torque'")
    convert = "urdf" if urdf else actuators
    spec = parsed(where, convert)
    try:
        model = spec.copy().compile()
    except ValueError as exc:
        raise ConfigError(f"{where}: MuJoCo cannot compile this model: {exc}") from None
    joints, links = [], []
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        kind = mujoco.mjtJoint(model.jnt_type[j])
        if kind not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise ConfigError(f"{where}: joint {name or j!r} is a {kind.name[6:].lower()} joint; allowed: hinge or "
                              "slide joints only (a serial arm on a fixed base)")
        if not name:
            raise ConfigError(f"{where}: joint number {j} has no name; every joint needs one (plant.weld names them)")
        joints.append(name)
        links.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[j])))
    if not joints:
        raise ConfigError(f"{where}: the model has no joints; allowed: a serial arm of hinge or slide joints")
    by_joint: dict[int, str] = {}
    for a in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator {a}"
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ConfigError(f"{where}: actuator {name!r} does not drive a joint; allowed: one motor per joint")
        j = int(model.actuator_trnid[a, 0])
        if j in by_joint:
            raise ConfigError(f"{where}: joint {joints[j]!r} is driven by two actuators ({by_joint[j]!r}, {name!r}); "
                              "allowed: one motor per joint")
        if not mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a):
            raise ConfigError(f"{where}: the actuator of joint {joints[j]!r} has no name; every actuator needs one")
        why = not_a_torque_motor(model, a)
        if why:
            raise ConfigError(f"{where}: actuator {name!r} (joint {joints[j]!r}) is not a torque motor: {why}; "
                              "allowed: <motor joint=... ctrlrange=\"-L L\"> (gain 1, no bias, no activation "
                              "dynamics but a first-order filter, gear 1, a symmetric ctrlrange in N m, no narrower "
                              "forcerange)" + ("" if actuators == "torque" else "; or plant.actuators = \"torque\" "
                              "makes position and velocity servos torque motors at their forcerange"))
        by_joint[j] = name
    missing = [joints[j] for j in range(len(joints)) if j not in by_joint]
    if missing:
        raise ConfigError(f"{where}: joint {missing[0]!r} has no motor; the simulator drives every joint by a torque "
                          "motor (add <motor joint=... ctrlrange=...> or weld it in the MJCF)")
    if len(set(links)) != len(links):
        raise ConfigError(f"{where}: a body carries two joints ({', '.join(links)}); allowed: one joint per body")
    if tool_site is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tool_site) < 0:
        sites = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in range(model.nsite)]
        raise ConfigError(f"{where}: plant.tool_site = {tool_site!r} is not a site of this model; allowed: "
                          + (", ".join(repr(s) for s in sites if s) or "none (the model has no named site)"))
    return Robot(name=spec.modelname or path.stem, mjcf_path=path, joints=tuple(joints),
                 actuators=tuple(by_joint[j] for j in range(len(joints))), links=tuple(links), site=tool_site,
                 convert=convert)


def _is_urdf(path: Path) -> bool:
    """Whether ``path``'s root element is ``<robot>`` (a URDF); an unreadable file is not (MuJoCo
    then says why it cannot read it)."""
    import xml.etree.ElementTree as ET

    try:
        for _, el in ET.iterparse(path, events=("start",)):
            return el.tag == "robot"
    except (OSError, ET.ParseError):
        return False
    return False


def not_a_torque_motor(model: mujoco.MjModel, a: int) -> str:
    """Why actuator ``a`` of ``model`` does not turn ``ctrl`` into that joint torque (N m) one for
    one, or ``""``.  The controllers' torque is written to ``ctrl`` and saturated at the
    ctrlrange, so a position servo (biastype affine, as Menagerie's arms ship), a gain or gear
    other than 1 or an unlimited or lopsided ctrlrange would make the plant apply another torque
    than the one logged.  A first-order filter (``dyntype="filter"`` or ``"filterexact"``) is a
    motor lag MuJoCo integrates (afismc.sim.realism): accepted, its time constant the file's."""
    gain, bias = model.actuator_gainprm[a], model.actuator_biasprm[a]
    lo, hi = (float(x) for x in model.actuator_ctrlrange[a])
    dyn = int(model.actuator_dyntype[a])
    filters = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))
    if dyn != int(mujoco.mjtDyn.mjDYN_NONE) and dyn not in filters:
        return f"it has activation dynamics other than a first-order filter ({mujoco.mjtDyn(dyn).name})"
    if dyn != int(mujoco.mjtDyn.mjDYN_NONE) and not model.actuator_dynprm[a, 0] > 0:
        return f"its filter's time constant (dynprm[0] = {float(model.actuator_dynprm[a, 0])!r} s) is not positive"
    if model.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE and np.any(bias[:3] != 0):
        return f"it has a bias force (biastype {mujoco.mjtBias(model.actuator_biastype[a]).name}, " \
               f"biasprm {bias[:3].tolist()}: a servo)"
    if model.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED or gain[0] != 1.0 or np.any(gain[1:3] != 0):
        return f"its gain is not 1 (gaintype {mujoco.mjtGain(model.actuator_gaintype[a]).name}, " \
               f"gainprm {gain[:3].tolist()})"
    if model.actuator_gear[a, 0] != 1.0:
        return f"its gear is {float(model.actuator_gear[a, 0])!r}"
    if not model.actuator_ctrllimited[a]:
        return "it has no ctrlrange (the torque limit, N m, is read from it)"
    if not hi > 0:
        return f"its ctrlrange [{lo!r}, {hi!r}] has no positive upper end (the torque limit, N m)"
    if lo != -hi:
        return f"its ctrlrange [{lo!r}, {hi!r}] is not symmetric"
    if model.actuator_forcelimited[a] and (model.actuator_forcerange[a, 0] > lo
                                           or model.actuator_forcerange[a, 1] < hi):
        return f"its forcerange {model.actuator_forcerange[a].tolist()} is narrower than its ctrlrange"
    return ""


@callbacks_off()
def build_spec(robot: Robot, options) -> mujoco.MjSpec:
    """``robot``'s MjSpec with the variants of ``options`` (a :class:`~afismc.sim.plant.PlantOptions`)
    applied; no XML text is edited."""
    spec = parsed(str(robot.mjcf_path), robot.convert).copy()   # parsed once per process (a copy is 25x cheaper)
    links, joints = robot.links, robot.joints
    mass = per_joint(options.mass_scale, len(links), "plant.mass_scale")
    inertia = per_joint(options.inertia_scale, len(links), "plant.inertia_scale")
    compiled = None

    def source() -> mujoco.MjModel:              # the file's own model, compiled once if needed
        nonlocal compiled
        compiled = compiled or parsed(str(robot.mjcf_path), robot.convert).copy().compile()
        return compiled

    def explicit(body, b: int) -> None:          # the body's compiled inertial, written into the spec
        m = source()
        body.mass, body.ipos, body.iquat = m.body_mass[b], m.body_ipos[b], m.body_iquat[b]
        body.inertia, body.explicitinertial = m.body_inertia[b], True

    bodies = list(spec.bodies)
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        # MuJoCo would recompute every inertial from the geoms and ignore the scales: every body's
        # compiled inertial is made explicit, and the compiler told to keep them
        for b, body in enumerate(bodies[1:], start=1):
            explicit(body, b)
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    factors = dict(zip(links, zip(mass, inertia)))
    for b, body in enumerate(bodies[1:], start=1):
        owner = body.name if body.name in factors else None
        if owner is None and not len(body.joints) and any(k != 1.0 for k in (*mass, *inertia)):
            # a body welded to a link (a gripper, a tool) moves with it and is scaled with it
            m, parent = source(), b
            while parent > 0 and owner is None:
                parent = int(m.body_parentid[parent])
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, parent)
                owner = name if name in factors else None
                if parent > 0 and owner is None and m.body_jntnum[parent]:
                    break                        # another joint's body: not this link's load
        if owner is None:
            continue
        km, ki = factors[owner]
        if not body.explicitinertial:            # inertia inferred from geoms: made explicit to scale it
            explicit(body, mujoco.mj_name2id(source(), mujoco.mjtObj.mjOBJ_BODY, body.name) if body.name else b)
        body.mass = body.mass * km
        body.inertia = np.asarray(body.inertia) * ki
        if np.isfinite(body.fullinertia[0]):     # unset fullinertia is [nan, 0, 0, 0, 0, 0]
            body.fullinertia = np.asarray(body.fullinertia) * ki
    for key in ("damping_nm_s_per_rad", "frictionloss_nm", "armature_kg_m2"):
        value = getattr(options, key)
        if value is None:
            continue
        values = per_joint(value, len(joints), f"plant.{key}")
        for name, v in zip(joints, values):
            joint = spec.joint(name)
            if key == "damping_nm_s_per_rad":
                joint.damping = [float(v), 0.0, 0.0]  # MuJoCo 4: [linear, higher-order terms]
            elif key == "frictionloss_nm":
                joint.frictionloss = float(v)
            else:
                joint.armature = float(v)
    weld(spec, robot, options.weld, options.weld_rad)
    # MuJoCo resets a diverging simulation to its start unless told not to: afismc stops it loudly
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    if options.timestep_s is not None:
        spec.option.timestep = options.timestep_s
    if options.integrator != "file":
        spec.option.integrator = _INTEGRATORS[options.integrator]
    return spec


def weld(spec: mujoco.MjSpec, robot: Robot, names: tuple[str, ...], angles_rad: tuple[float, ...]) -> None:
    """Remove the welded joints (and their motors); fix their bodies at the weld angles (rad; m for a
    slide joint)."""
    if len(names) != len(angles_rad):
        raise ConfigError(f"plant.weld names {len(names)} joints but plant.weld_rad has "
                          f"{len(angles_rad)} angles; give one angle per welded joint")
    if len(set(names)) != len(names):
        raise ConfigError(f"plant.weld names a joint twice: {list(names)}")
    joints = robot.joints
    if len(set(names)) >= len(joints):
        raise ConfigError(f"plant.weld welds every joint of {robot.name} ({', '.join(joints)}); allowed: at "
                          "most all but one")
    for name, angle in zip(names, angles_rad):
        if name not in joints:
            raise ConfigError(f"plant.weld: model {robot.name} has no joint {name!r}; allowed: " + ", ".join(joints))
        joint = spec.joint(name)
        lo, hi = (float(x) for x in joint.range)
        if lo < hi and not lo <= angle <= hi:
            raise ConfigError(f"plant.weld_rad: {name} = {angle} rad is outside its range [{lo}, {hi}] rad")
        if np.any(np.asarray(joint.pos) != 0.0):
            raise ConfigError(f"plant.weld: joint {name} is not at its body's origin; cannot weld it")
        body = joint.parent
        axis = np.asarray(joint.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:      # a slide: the body moved along its axis (m)
            along = np.empty(3)
            mujoco.mju_rotVecQuat(along, axis, np.asarray(body.quat, dtype=float))
            body.pos = np.asarray(body.pos, dtype=float) + angle * along
        else:
            turn = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
            q = np.empty(4)
            mujoco.mju_mulQuat(q, np.asarray(body.quat, dtype=float), turn)
            body.quat = q
        act = robot.actuators[joints.index(name)]
        spec.delete(spec.actuator(act))
        spec.delete(joint)
    for eq in list(spec.equalities):             # a joint coupling (a URDF's mimic) of welded joints goes
        if eq.type == mujoco.mjtEq.mjEQ_JOINT and {eq.name1, eq.name2} & set(names):
            if not {eq.name1, eq.name2} - {""} <= set(names):
                raise ConfigError(f"plant.weld: joint {eq.name1!r} and joint {eq.name2!r} are coupled (an equality "
                                  "constraint, a URDF's mimic); weld both or neither")
            spec.delete(eq)
