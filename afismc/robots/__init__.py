"""The robots: one record per arm (:class:`Robot`), and the beliefs a controller computes from.

A belief is never the plant.  Every belief offers, vectorised over leading axes (shape (..., n)):

* ``mass_matrix(q) -> (..., n, n)``  kg m^2
* ``coriolis(q, dq) -> (..., n)``     N m, c(q, dq) = C(q, dq) dq
* ``gravity(q) -> (..., n)``          N m
* ``bias(q, dq) -> (..., n)``         N m, N(q, dq) = c + g
* ``terms_into(q, dq, M, N)``          M(q) and N(q, dq) for (B, n) inputs into preallocated
  (B, n, n) and (B, n) arrays (compiled)
* ``gravity_into(q, g)``               g(q) into a preallocated (B, n) array (compiled)
* ``kernels()``                        the compiled functions behind the two, for compiled callers
  (:class:`BeliefKernels`)

Registered robots (:data:`ROBOTS`): ``planar3`` and ``puma560``, each one module of this package
plus its MJCF in ``models/``; any other arm comes from its MJCF (``plant.mjcf``).  Every robot has
the belief ``"mujoco"`` (a second MuJoCo model, :mod:`afismc.robots.mujoco_belief`); the registered
ones add their analytic models, the oracles.
"""

from __future__ import annotations

from afismc.errors import ConfigError
from afismc.robots import planar3, puma560
from afismc.robots.beliefs import Belief, BeliefKernels
from afismc.robots.mujoco_belief import MujocoBelief, MujocoBeliefOptions
from afismc.robots.planar3 import Planar3AsPrinted, Planar3Corrected, Planar3Params
from afismc.robots.puma560 import Puma560Belief, Puma560Params
from afismc.robots.robot import MODELS_DIR, Robot, build_spec, robot_from_mjcf

#: the registered robots, by name (``plant.model``)
ROBOTS: dict[str, Robot] = {r.name: r for r in (planar3.ROBOT, puma560.ROBOT)}



def robot_of(plant) -> Robot:
    """The robot of plant options (``mjcf`` read from its file, else ``model`` registered), or of
    a registered robot's name."""
    if isinstance(plant, str):
        name, mjcf, urdf, site, actuators = plant, None, None, None, "file"
    else:
        name, mjcf, urdf, site = plant.model, plant.mjcf, plant.urdf, plant.tool_site
        actuators = plant.actuators
    if mjcf is not None and urdf is not None:
        raise ConfigError(f"plant.mjcf = {mjcf!r} and plant.urdf = {urdf!r} both name the arm; allowed: one of them")
    if urdf is not None and actuators != "file":
        raise ConfigError(f"plant.actuators = {actuators!r} with plant.urdf: a URDF's motors are torque motors "
                          "already; allowed: leave plant.actuators out")
    if mjcf is not None or urdf is not None:
        key = "plant.mjcf" if mjcf is not None else "plant.urdf"
        if name != "planar3":
            raise ConfigError(f"plant.model = {name!r} and {key} = {mjcf or urdf!r} both name the arm; allowed: one "
                              "of them")
        return robot_from_mjcf(mjcf if mjcf is not None else str(urdf), site, actuators, key)
    if actuators != "file":
        raise ConfigError(f"plant.actuators = {actuators!r}: robot {name}'s motors are torque motors already; "
                          "plant.actuators is for an arm read from plant.mjcf")
    try:
        robot = ROBOTS[name]
    except KeyError:
        raise ConfigError(f"plant.model = {name!r} is not a registered robot; allowed: "
                          + ", ".join(repr(n) for n in ROBOTS) + " (or plant.mjcf = your arm's MJCF)") from None
    if site is not None and site != robot.site:
        raise ConfigError(f"plant.tool_site = {site!r}: robot {name} has its tool site {robot.site!r}; "
                          "plant.tool_site is for an arm read from plant.mjcf")
    return robot


def make_belief(plant, name: str, options: MujocoBeliefOptions | None = None) -> Belief:
    """The belief ``name`` about a plant (its :class:`~afismc.sim.plant.PlantOptions`, or a
    registered robot's name): one of the robot's analytic beliefs, or ``"mujoco"`` built with
    ``options``; an unknown name lists the robot's."""
    robot = robot_of(plant)
    weld, weld_rad = ((), ()) if isinstance(plant, str) else (plant.weld, plant.weld_rad)
    if name == "mujoco":
        return MujocoBelief(robot, weld, weld_rad, options or MujocoBeliefOptions())
    if options is not None and options != MujocoBeliefOptions():
        raise ConfigError(f"belief_model is set but belief = {name!r}; belief_model makes the belief 'mujoco' "
                          "wrong on purpose (set belief = 'mujoco', or remove belief_model)")
    try:
        make = robot.beliefs[name]
    except KeyError:
        known = ", ".join(repr(n) for n in ("mujoco", *robot.beliefs))
        raise ConfigError(f"key 'belief' = {name!r} is not allowed for model {robot.name!r}; allowed: "
                          f"{known}") from None
    return make(weld, weld_rad)


__all__ = ["Belief", "BeliefKernels", "MODELS_DIR", "MujocoBelief", "MujocoBeliefOptions", "ROBOTS",
           "Robot", "build_spec", "make_belief", "robot_from_mjcf", "robot_of", "Planar3Corrected", "Planar3AsPrinted",
           "Planar3Params", "Puma560Belief", "Puma560Params"]
