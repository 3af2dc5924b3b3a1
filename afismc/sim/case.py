"""One simulation case: its config, its random draws, and everything built from them to run it.

A :class:`CaseConfig` says everything that makes a run (it is what gets logged).  From it:

* :func:`draw` makes the case's randomness from its seed, the one place that does (link masses
  and inertias, encoder noise, disturbance amplitudes; the input gain is fixed by the config),
  in a fixed order, so that run k of a study and ``afismc run`` of the same case draw the same;
* :func:`assemble` builds the plant (with the drawn links), the belief, the controller and the
  reference arrays: an :class:`Assembled` case, ready for :mod:`afismc.sim.simulate`;
* :func:`case_from_dict` validates plain data (an experiment file's merged tables) into a config.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from afismc.config import ConfigDataclass, build, param
from afismc.controllers import Context, Controller, controller_class, controller_config, make_controller
from afismc.errors import ConfigError
from afismc.robots import MujocoBeliefOptions, make_belief, robot_of
from afismc.robots.kinematics import SiteKinematics
from afismc.sim import metrics, references, uncertainty
from afismc.sim.plant import Plant, PlantOptions, active_joints
from afismc.sim.realism import ActuatorConfig, SensorConfig


@dataclass(frozen=True)
class CaseConfig:
    """One simulation: everything that makes it, resolved (this is what gets logged)."""
    name: str = param(doc="the case's name (its files are named after it)")
    controller: str = param(doc="a registered controller (afismc list)")
    controller_params: ConfigDataclass | None = param(None, doc="the controller's frozen config (its Config dataclass)")
    belief: str = param("corrected", doc="the controller's model: mujoco (any arm: a second MuJoCo model, see "
                                         "belief_model); planar3 corrected | as_printed; puma560 nominal | "
                                         "no_friction | rigid")
    belief_model: MujocoBeliefOptions = param(MujocoBeliefOptions(), doc="how belief = 'mujoco' differs from the "
                                              "plant's MJCF (its own file, link scales, friction, armature)")
    plant: PlantOptions = param(PlantOptions(), doc="the true plant (model, integration, variants)")
    reference: references.ReferenceConfig = param(references.RampRef(),
                                                  doc="the reference trajectory (a table with its kind)")
    uncertainty: uncertainty.UncertaintyConfig = param(uncertainty.UncertaintyConfig(),
                                                       doc="parameter, actuator, disturbance and noise uncertainty")
    actuator: ActuatorConfig = param(ActuatorConfig(), doc="the loop's actuator: transport delay, slew limit, "
                                     "motor lag (afismc.sim.realism; default: an ideal torque source)")
    sensor: SensorConfig = param(SensorConfig(), doc="the loop's sensor: encoder quantization, velocity estimate "
                                 "(afismc.sim.realism; default: q and dq exact)")
    duration_s: float = param(10.0, gt=0.0, le=3600.0, doc="simulated time, s")
    control_period_s: float = param(0.001, gt=0.0, le=1.0, doc="control tick, s (a multiple of the timestep)")
    seed: int = param(0, ge=0, doc="seed of the case's random draws")
    start: Literal["on_reference", "at_rest_on_reference"] = param(
        "on_reference", doc="initial state: q_d(0) with dq_d(0), or q_d(0) at rest (a step always "
                            "starts at rest before its step)")
    thesis: dict[str, float] | None = param(None, doc="{metric name: the thesis's value}, or None")

    @property
    def n_steps(self) -> int:
        """Control ticks in the run."""
        return int(round(self.duration_s / self.control_period_s))


# --- randomness ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Draws:
    """A case's random draws (and its fixed actuator gain), made by :func:`draw`."""
    link_scales: np.ndarray                   # (n_links,) factor on each link's mass and inertia, 1
    noise_q_rad: np.ndarray | None            # (N, n) encoder angle noise, rad; None without noise
    noise_dq_rad_s: np.ndarray | None         # (N, n) velocity noise, rad/s; None without noise
    disturbance_amplitude_nm: np.ndarray      # (n,) amplitude of d(t), N m (zeros without one)
    input_gain: float                         # delivered / commanded torque, 1


def draw(case: CaseConfig, n_joints: int) -> Draws:
    """Everything random about ``case``, from its seed, in this order: link masses and inertias
    (``uncertainty.param_spread``), angle noise, velocity noise, disturbance amplitudes
    (``disturbance_spread``).  A quantity that is not random draws nothing."""
    u = case.uncertainty
    rng = np.random.default_rng(case.seed)
    n_links = len(robot_of(case.plant).links)
    scales = uncertainty.link_scales(u, n_links, rng)
    nq, ndq = uncertainty.measurement_noise(u, case.n_steps, n_joints, rng)
    amp = uncertainty.disturbance_amplitude_nm(u, n_joints, rng)
    return Draws(scales, nq if u.noise_q_rad else None, ndq if u.noise_dq_rad_s else None, amp,
                 1.0 + u.input_gain_error)


def plant_options(case: CaseConfig, draws: Draws) -> PlantOptions:
    """The case's plant with the drawn link scales applied on top of its own."""
    return uncertainty.scaled_plant(case.plant, draws.link_scales)


# --- assembly -------------------------------------------------------------------------------------

@dataclass
class Assembled:
    """A case built for running: plant, controller, time grid, reference and draws."""
    case: CaseConfig
    plant: Plant
    controller: Controller
    t_s: np.ndarray                           # (N,) tick times, s
    q_des_rad: np.ndarray                     # (N, n)
    dq_des_rad_s: np.ndarray                  # (N, n)
    ddq_des_rad_s2: np.ndarray                # (N, n)
    tip_des_m: np.ndarray                     # (N, 3) tool point of q_d, world frame
    draws: Draws
    disturbance_wave: np.ndarray              # (N,) d(t) / amplitude: 0, 1 or sin(2 pi f t)

    @property
    def q0_dq0(self) -> tuple[np.ndarray, np.ndarray]:
        """Initial state (rad, rad/s), see :func:`initial_state`."""
        return initial_state(self.case, self.q_des_rad, self.dq_des_rad_s)

    def disturbance_nm(self) -> np.ndarray:
        """d(t) of every tick, N m, (N, n)."""
        return self.draws.disturbance_amplitude_nm * self.disturbance_wave[:, None]


#: the deepest overlap of two of the arm's own bodies a start pose may have, m (a URDF's collision
#: meshes often touch at the joints by a fraction of a millimetre)
SELF_CONTACT_M = 1e-3

#: the largest reference angle, rad, and the most a single run may record, bytes
Q_LIMIT_RAD = 1000.0
RECORD_LIMIT_BYTES = 2 * 1024**3


def record_bytes(case: CaseConfig, n_signals: int = 8) -> int:
    """Bytes a recorded run of ``case`` allocates (every signal of afismc.signals, float64)."""
    n = len(active_joints(case.plant))
    nb = len(robot_of(case.plant).links) + 1
    per_tick = 8 * (n * (8 + n_signals) + 6 + nb * 7)
    return case.n_steps * per_tick


def check_record_size(case: CaseConfig, n_signals: int = 8) -> None:
    """A recorded run must fit RECORD_LIMIT_BYTES (a study records nothing and has no such limit)."""
    size = record_bytes(case, n_signals)
    if size > RECORD_LIMIT_BYTES:
        raise ConfigError(f"case {case.name!r}: duration_s / control_period_s = {case.n_steps} ticks would record "
                          f"{size / 1024**3:.1f} GiB; allowed: at most {RECORD_LIMIT_BYTES / 1024**3:.0f} GiB for a "
                          "recorded run: shorten duration_s, raise control_period_s, or run it as a study "
                          "([montecarlo] / [sweep]), which records nothing")


def assemble(case: CaseConfig, controller: Controller | None = None) -> Assembled:
    """Build ``case`` (its plant from its draws).  ``controller``, if given, is reused (reset to a
    new run): it must be the case's controller, params and belief (a study reuses one per worker)."""
    if case.n_steps < 1:
        raise ConfigError(f"case {case.name!r}: duration_s = {case.duration_s} is less than one control_period_s "
                          f"= {case.control_period_s}; allowed: at least one tick")
    n = len(active_joints(case.plant))
    draws = draw(case, n)
    plant = Plant(plant_options(case, draws), case.control_period_s)
    if controller is None:
        controller = controller_for(case, plant)
    controller.reset(1)
    t = np.arange(case.n_steps) * plant.control_period_s
    q_des, dq_des, ddq_des = reference_arrays(case.reference, case.n_steps, plant.control_period_s, n, case.plant)
    out = Assembled(case, plant, controller, t, q_des, dq_des, ddq_des,
                    tip_reference(case.plant, case.reference, case.n_steps, plant.control_period_s, n),
                    draws, disturbance_wave(case.uncertainty, case.n_steps, plant.control_period_s))
    touching = plant.self_contacts(out.q0_dq0[0], SELF_CONTACT_M)
    if touching:
        a, b, depth_m = touching[0]
        raise ConfigError(f"case {case.name!r}: at its start pose (q0 = {np.round(out.q0_dq0[0], 4).tolist()} rad) the "
                          f"arm touches itself: bodies {a!r} and {b!r} overlap by {depth_m * 1e3:.3g} mm "
                          f"({len(touching)} such contacts); allowed: a start pose where no two of its bodies "
                          f"overlap by more than {SELF_CONTACT_M * 1e3:g} mm (choose another q0_rad, or give "
                          "those geoms contype=\"0\" in the model)")
    return out


def controller_for(case: CaseConfig, plant: Plant) -> Controller:
    """The case's controller with its belief, for ``plant``'s joints, tick and limits."""
    belief = make_belief(case.plant, case.belief, case.belief_model)
    ctx = Context(belief, plant.n_joints, plant.control_period_s, plant.torque_limit_nm)
    return make_controller(case.controller, case.controller_params, ctx)


@functools.lru_cache(maxsize=64)
def reference_arrays(reference, n_steps: int, dt_s: float, n_joints: int, plant: PlantOptions | None = None):
    """(q_d, dq_d, ddq_d), each (N, n), of a reference on the tick grid, for ``plant``'s arm
    (cached: a study's runs share them; the arrays are read-only)."""
    t = np.arange(n_steps) * dt_s
    with np.errstate(all="ignore"):
        arrays = references.sample(reference, t, n_joints, plant)
    names = ("q_d", "dq_d", "ddq_d")
    for name, a in zip(names, arrays):
        if not np.isfinite(a).all():
            raise ConfigError(f"reference ({reference.kind}): {name} is not finite; check its keys "
                              "(afismc list --params reference." + reference.kind + ")")
        a.flags.writeable = False
    if np.abs(arrays[0]).max() > Q_LIMIT_RAD:
        raise ConfigError(f"reference ({reference.kind}): q_d reaches {np.abs(arrays[0]).max():.3g} rad; allowed: "
                          f"|q_d| <= {Q_LIMIT_RAD:g} rad")
    return arrays


@functools.lru_cache(maxsize=64)
def tip_reference(plant: PlantOptions, reference, n_steps: int, dt_s: float, n_joints: int) -> np.ndarray:
    """The tool point of q_d at every tick (world m, (N, 3)), read-only and cached."""
    tip = tip_function(plant)(reference_arrays(reference, n_steps, dt_s, n_joints, plant)[0])
    tip.flags.writeable = False
    return tip


@functools.lru_cache(maxsize=64)
def disturbance_wave(unc: uncertainty.UncertaintyConfig, n_steps: int, dt_s: float) -> np.ndarray:
    """d(t) / amplitude at every tick (read-only, cached): see :func:`uncertainty.disturbance_wave`."""
    wave = uncertainty.disturbance_wave(unc, np.arange(n_steps) * dt_s)
    wave.flags.writeable = False
    return wave


def initial_state(case: CaseConfig, q_des: np.ndarray, dq_des: np.ndarray):
    """(q rad, dq rad/s) at t = 0: on the reference, or for a step, at its value before the step."""
    if isinstance(case.reference, references.StepRef):
        (q0,), _, _ = references.sample(case.reference, np.array([-1.0]), len(q_des[0]))
        return q0, np.zeros_like(q0)
    if case.start == "on_reference":
        return q_des[0], dq_des[0]
    return q_des[0], np.zeros_like(q_des[0])


def tip_function(plant: PlantOptions):
    """The arm's forward kinematics: q (rad, (N, n)) -> tool point (world m, (N, 3)): its closed
    form where the robot has one (independent of MuJoCo), else its own MuJoCo kinematics; an arm
    without a tool site has no tool point (NaN)."""
    robot = robot_of(plant)
    closed = robot.tool_position(plant.weld, plant.weld_rad) if robot.tool_position is not None else None
    if closed is not None:
        return closed
    if robot.site is None:
        return lambda q: np.full((len(q), 3), np.nan)
    return SiteKinematics(robot, plant.weld, plant.weld_rad).forward


# --- from plain data ------------------------------------------------------------------------------

#: the keys of a case that name a file: (table, key)
FILE_KEYS = (("plant", "mjcf"), ("plant", "urdf"), ("belief_model", "mjcf"))


def with_files_resolved(table: dict, base: Path, where: str) -> dict:
    """``table`` (a case or the defaults) with its file keys (:data:`FILE_KEYS`, and a law named
    as ``file.py:Class``) made absolute paths, relative ones taken from ``base`` (the experiment
    file's folder); a copy.  Naming a
    registered ``plant.model`` beside ``plant.mjcf`` is refused (one of them says which arm)."""
    out = dict(table)
    law = out.get("controller")
    if isinstance(law, str) and ".py:" in law:          # a law in a file: laws.py:Class
        file, _, cls = law.rpartition(":")
        file_path = Path(file).expanduser()
        out["controller"] = f"{(file_path if file_path.is_absolute() else base / file_path).resolve()}:{cls}"
    for outer, key in FILE_KEYS:
        sub = out.get(outer)
        if not isinstance(sub, dict) or key not in sub:
            continue
        value = sub[key]
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where}: key '{outer}.{key}' = {value!r} must be the path of an MJCF file (a string)")
        if outer == "plant" and "model" in sub:
            raise ConfigError(f"{where}: keys 'plant.model' and 'plant.{key}' both name the arm; allowed: one of them")
        path = Path(value).expanduser()
        out[outer] = dict(sub, **{key: str((path if path.is_absolute() else base / path).resolve())})
    return out



def merge(base: dict, over: dict) -> dict:
    """``over`` merged onto ``base`` (tables key by key, anything else replaced), as new dicts."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def sweep_files_resolved(sweep, base: Path, where: str):
    """A ``[sweep]`` table with each level's file keys, and a grid's values of them (``controller``,
    ``plant.mjcf``, ``belief_model.mjcf``), resolved as :func:`with_files_resolved` does (anything
    not shaped like axes of levels or a grid of lists is left for the sweep's own checks to refuse)."""
    if not isinstance(sweep, dict):
        return sweep
    out = dict(sweep)
    if isinstance(sweep.get("axes"), list):
        axes = []
        for i, axis in enumerate(sweep["axes"]):
            if isinstance(axis, dict) and isinstance(axis.get("levels"), list):
                axis = dict(axis, levels=[with_files_resolved(lv, base, f"{where}: sweep.axes[{i}].levels[{j}]")
                                          if isinstance(lv, dict) else lv for j, lv in enumerate(axis["levels"])])
            axes.append(axis)
        out["axes"] = axes
    grid = sweep.get("grid")
    if isinstance(grid, dict):
        out["grid"] = dict(grid)
        for key in ("controller", *(f"{a}.{b}" for a, b in FILE_KEYS)):
            if isinstance(grid.get(key), list):
                outer, _, inner = key.partition(".")
                tables = [with_files_resolved({outer: {inner: v}} if inner else {outer: v}, base,
                                              f"{where}: sweep.grid.{key}") for v in grid[key]]
                out["grid"][key] = [tb[outer][inner] if inner else tb[outer] for tb in tables]
    return out


def case_from_dict(defaults: dict, raw: dict, where: str = "<case>", check: bool = True) -> CaseConfig:
    """Merge a case table onto the defaults and validate it into a :class:`CaseConfig`.

    Controller parameters merge per controller (``afismc`` starts from the ``ismc`` table, so the
    two share their base gains); a case's ``reference`` replaces the default one when its
    ``kind`` differs.  Everything that needs the whole case (timing against the model's timestep,
    a path against the workspace) is checked by building it, unless ``check`` is false (keys,
    types and ranges are checked either way; a study builds one cell of each kind fully).
    """
    for key, value in (("defaults", defaults), ("case", raw)):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: the {key} must be a table")
    d_ref = defaults.get("reference")
    merged = merge({k: v for k, v in defaults.items() if k not in ("controller_params", "reference")},
                   {k: v for k, v in raw.items() if k not in ("controller_params", "reference")})
    controller = merged.get("controller")
    if not isinstance(controller, str):
        raise ConfigError(f"{where}: missing required key 'controller' (a string)")
    try:
        controller_class(controller)      # unknown name -> error listing the known ones
    except ConfigError as exc:
        raise ConfigError(f"{where}: key 'controller': {exc}") from None
    merged["controller_params"] = _controller_params(controller, defaults, raw, where)
    merged["reference"] = _reference(d_ref, raw.get("reference"), where)
    thesis = merged.get("thesis")
    if thesis is not None:
        if not isinstance(thesis, dict):
            raise ConfigError(f"{where}: key 'thesis' must be a table of metric = value")
        for k, v in thesis.items():
            if k not in metrics.ALL_METRICS:
                raise ConfigError(f"{where}: key 'thesis.{k}' is not a metric; allowed: "
                                  + ", ".join(sorted(metrics.ALL_METRICS)))
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(float(v)):
                raise ConfigError(f"{where}: key 'thesis.{k}' = {v!r} must be a finite number")
        merged["thesis"] = {k: float(v) for k, v in thesis.items()}
    case = build(CaseConfig, merged, where=where)
    if "belief" not in merged:                  # the arm's own default: its analytic model, or MuJoCo's
        try:
            case = dataclasses.replace(case, belief=robot_of(case.plant).default_belief)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if not check:
        return case
    try:
        assemble(case)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return case


def _controller_params(controller: str, defaults: dict, raw: dict, where: str):
    dparams = defaults.get("controller_params", {})
    if not isinstance(dparams, dict):
        raise ConfigError(f"{where}: defaults.controller_params must be a table of per-controller tables")
    for key, table in dparams.items():
        try:
            controller_class(key)
        except ConfigError as exc:
            raise ConfigError(f"{where}: defaults.controller_params.{key}: {exc}") from None
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: defaults.controller_params.{key} must be a table")
    chain = ["ismc", "afismc"] if controller == "afismc" else [controller]
    params: dict = {}
    for c in chain:
        params = merge(params, dparams.get(c, {}))
    own = raw.get("controller_params", {})
    if own is not None and not isinstance(own, dict):
        raise ConfigError(f"{where}: key 'controller_params' must be a table")
    return controller_config(controller, merge(params, own or {}), where)


def _reference(d_ref, c_ref, where: str):
    for key, value in (("defaults.reference", d_ref), ("reference", c_ref)):
        if value is not None and not isinstance(value, dict):
            raise ConfigError(f"{where}: key '{key}' must be a table with a 'kind'")
    if c_ref is not None and d_ref is not None and c_ref.get("kind", d_ref.get("kind")) != d_ref.get("kind"):
        ref_raw = c_ref
    else:
        ref_raw = merge(d_ref or {}, c_ref or {})
    return references.reference_from_dict(ref_raw, where)
