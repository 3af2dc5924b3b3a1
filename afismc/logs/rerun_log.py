"""The look of a run: a Rerun recording (``.rrd``) built with columnar logging.

Entities (timeline ``sim_time``, a duration in simulated seconds):

======================================  ==========================================================
``/world/<body>``                       Transform3D per step (world pose of the MuJoCo body)
``/world/<body>/<geom>``                the body's MuJoCo geoms (static: capsules, cylinders,
                                        boxes, spheres, ellipsoids), in the body frame
``/world/static/<geom>``                the world body's geoms
``/world/tip/reference``                the reference tool path (static line strip), m
``/world/tip/actual``                   the tool point per step (drawn as a trail), m
``/plots/q/<joint>/{q,q_d}``            angle and reference, rad
``/plots/e/<joint>``                    tracking error e = q - q_d, rad
``/plots/tau/<joint>/{tau,nominal,switching}``   commanded torque and its parts, N m
``/plots/s/<joint>``                    sliding variable, rad/s
``/plots/gains/<joint>/{kp,ki}``        scheduled gains, 1/s and 1/s^2
======================================  ==========================================================

The same function draws a run from its in-memory result and from its MCAP alone
(:func:`record_from_mcap`), so the two ``.rrd`` files can be compared.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from afismc.errors import RecordError
from afismc.files import atomic
from afismc.logs.mcap_log import read_mcap, verify
from afismc.plots import other_signals
from afismc.robots.mjc import callbacks_off
from afismc.signals import (
    BODY_POS_M,
    BODY_QUAT_WXYZ,
    KI,
    KP,
    Q_DES_RAD,
    Q_RAD,
    TAU_CMD_NM,
    TAU_NOMINAL,
    TAU_SWITCHING,
    TIP_DES_M,
    TIP_M,
    S,
    ctrl,
    law_name,
)

TIMELINE = "sim_time"


@dataclass
class RunRecord:
    """What a recording is drawn from."""
    title: str                      # experiment/case
    t_s: np.ndarray                 # (N,) s
    signals: dict[str, np.ndarray]  # RunResult.signals names
    joint_names: list[str]
    body_names: list[str]
    mjcf_xml: str | None            # the compiled model as it ran (None: not compiled, see ``note``)
    #: the live model a run was simulated with (meshes and all), drawn instead of ``mjcf_xml``
    model: mujoco.MjModel | None = None
    #: why the arm's geoms are not drawn (a record's MJCF that names files), or ""
    note: str = ""

    @property
    def recording_id(self) -> str:
        return "afismc-" + hashlib.sha256(self.title.encode()).hexdigest()[:16]


def record_from_result(result, plant, experiment_name: str = "") -> RunRecord:
    return RunRecord(f"{experiment_name}/{result.case.name}", result.t_s, result.signals,
                     list(plant.joint_names), list(plant.body_names), plant.mjcf(), model=plant.model)


#: what makes MuJoCo open a file while it compiles an MJCF: elements, and attributes of any element
_FILE_ELEMENTS = ("include",)
_FILE_ATTRIBUTES = ("file", "meshdir", "texturedir", "assetdir", "fileright", "fileleft", "fileup", "filedown",
                    "filefront", "fileback")


def self_contained(xml: str, where: str) -> str:
    """``xml`` if it names no file MuJoCo would open (an include, a mesh, a texture, a directory);
    a record's MJCF is compiled only then, so a crafted record cannot make the viewer read a path
    of its author's choosing (a run's own plant is drawn live, meshes and all)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise RecordError(f"{where}: its plant.xml is not XML: {exc}") from None
    for el in root.iter():
        names = [a for a in el.attrib if a in _FILE_ATTRIBUTES]
        if el.tag in _FILE_ELEMENTS or names:
            what = f"<{el.tag} {names[0]}={el.attrib[names[0]]!r}>" if names else f"<{el.tag}>"
            raise RecordError(f"{where}: its plant.xml names a file ({what}); a record is drawn only from its own "
                              "contents, so this one is not compiled")
    return xml


def record_from_mcap(run, where: str = "record") -> RunRecord:
    """A RunRecord from an :class:`afismc.logs.mcap_log.McapRun` (nothing else is read: its MJCF
    is compiled only if :func:`self_contained`; one that names files, an arm with mesh files, is
    drawn without its geoms: the bodies' motion, the tool's path and every plot, ``note`` says why)."""
    meta = run.metadata["afismc.run"]
    xml, note = run.attachments["plant.xml"].decode(), ""
    try:
        xml = self_contained(xml, where)
    except RecordError as exc:
        xml, note = None, f"{exc}; its geoms are not drawn"
    return RunRecord(f"{meta['experiment']}/{meta['case']}", run.t_s, run.signals, run.joint_names,
                     run.body_names, xml, note=note)


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(q_wxyz)[..., [1, 2, 3, 0]]


def _rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, q_wxyz)
    return r.reshape(3, 3) @ v


def _log_geoms(rr, rec, model: mujoco.MjModel, body_path: dict[int, str]) -> None:
    """Every geom of the model as a static primitive under its body's entity."""
    G = mujoco.mjtGeom
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        path = f"{body_path[b]}/{name}"
        pos = model.geom_pos[g].copy()
        quat = model.geom_quat[g].copy()
        size = model.geom_size[g]
        rgba = (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
        typ = int(model.geom_type[g])
        q = rr.Quaternion(xyzw=_xyzw(quat))
        if typ == G.mjGEOM_CAPSULE:   # MuJoCo: centred on the geom frame; Rerun: from 0 along +z
            start = pos + _rotate(quat, np.array([0.0, 0.0, -size[1]]))
            arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start],
                                 quaternions=[q], colors=[rgba])
        elif typ == G.mjGEOM_CYLINDER:
            arch = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos],
                                  quaternions=[q], colors=[rgba])
        elif typ == G.mjGEOM_BOX:
            arch = rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[q], colors=[rgba],
                              fill_mode="solid")
        elif typ == G.mjGEOM_SPHERE:
            arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=[pos], colors=[rgba],
                                   fill_mode="solid")
        elif typ == G.mjGEOM_ELLIPSOID:
            arch = rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=[q], colors=[rgba],
                                   fill_mode="solid")
        elif typ == G.mjGEOM_MESH and model.geom_dataid[g] >= 0:   # the compiled mesh, in the geom's frame
            m = int(model.geom_dataid[g])
            v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
            f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
            rr.log(path, rr.Transform3D(translation=pos, quaternion=q), static=True, recording=rec)
            arch = rr.Mesh3D(vertex_positions=model.mesh_vert[v0:v0 + nv], triangle_indices=model.mesh_face[f0:f0 + nf],
                             albedo_factor=rgba)
        else:
            continue
        rr.log(path, arch, static=True, recording=rec)


def _series(rr, rec, path: str, t_s: np.ndarray, values: np.ndarray, name: str, colour=None) -> None:
    style = rr.SeriesLines(names=[name]) if colour is None else rr.SeriesLines(names=[name], colors=[colour])
    rr.log(path, style, static=True, recording=rec)
    rr.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t_s)],
                    columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
                    recording=rec)


def blueprint(record: RunRecord):
    import rerun.blueprint as rrb

    sig = record.signals
    plots = [rrb.TimeSeriesView(origin="/plots/q", name="q and q_d (rad)"),
             rrb.TimeSeriesView(origin="/plots/e", name="error e = q - q_d (rad)"),
             rrb.TimeSeriesView(origin="/plots/tau", name="torque: total, nominal, switching (N m)")]
    if ctrl(S) in sig:
        plots.append(rrb.TimeSeriesView(origin="/plots/s", name="sliding variable s (rad/s)"))
    if ctrl(KP) in sig:
        plots.append(rrb.TimeSeriesView(origin="/plots/gains", name="scheduled gains kp (1/s), ki (1/s^2)"))
    plots += [rrb.TimeSeriesView(origin=f"/plots/signals/{law_name(k)}", name=law_name(k)) for k in other_signals(sig)]
    trail = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative())
    # camera: looking at the tool path from -y (the planar arm's plane is x-z), back by the reach
    view3d = rrb.Spatial3DView(origin="/world", name=record.title, time_ranges=[trail],
                               eye_controls=_eye(record))
    return rrb.Blueprint(rrb.Horizontal(view3d, rrb.Grid(*plots), column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIMELINE, play_state="following"),
                         collapse_panels=True)


# one colour per case when several share a plot (matplotlib's tab10), joints in lighter shades
CASE_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
                (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def _shade(colour, j: int) -> list[int]:
    f = min(0.2 * j, 0.6)
    return [int(round(c + (255 - c) * f)) for c in colour]


@callbacks_off()
def _log_run(rr, rec, record: RunRecord, root: str = "", label: str = "", colour=None) -> None:
    """Every entity of one run under ``root`` ("" or "/cases/<name>"); series names get ``label``
    and, given a ``colour``, that colour (joint j a lighter shade of it)."""
    t, sig = record.t_s, record.signals
    model = record.model
    if model is None and record.mjcf_xml is not None:
        try:
            model = mujoco.MjModel.from_xml_string(record.mjcf_xml)
        except ValueError as exc:
            raise RecordError(f"{record.title}: its plant.xml does not compile: {str(exc).splitlines()[0]}") from None
    names = list(record.body_names)
    if model is not None:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
        if names != list(record.body_names):
            raise RecordError(f"{record.title}: the MJCF's bodies {names} are not the logged {record.body_names}")
    world = f"{root}/world"
    body_path = {0: f"{world}/static", **{b: f"{world}/{n}" for b, n in enumerate(names, start=1)}}
    rr.log(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, recording=rec)
    if model is not None:
        _log_geoms(rr, rec, model, body_path)
    else:
        rr.log(f"{world}/note", rr.TextDocument(record.note), static=True, recording=rec)
    time_col = [rr.TimeColumn(TIMELINE, duration=t)]
    for b, n in enumerate(names):
        rr.send_columns(body_path[b + 1], indexes=time_col,
                        columns=rr.Transform3D.columns(translation=sig[BODY_POS_M][:, b],
                                                       quaternion=_xyzw(sig[BODY_QUAT_WXYZ][:, b])),
                        recording=rec)
    rr.log(f"{world}/tip/reference", rr.LineStrips3D([sig[TIP_DES_M]], radii=[0.002], colors=[[40, 40, 40]]),
           static=True, recording=rec)
    rr.send_columns(f"{world}/tip/actual", indexes=time_col,
                    columns=rr.Points3D.columns(positions=sig[TIP_M]).partition(np.ones(len(t), dtype=int)),
                    recording=rec)
    rr.log(f"{world}/tip/actual", rr.Points3D.from_fields(radii=[0.004], colors=[[220, 40, 40]]),
           static=True, recording=rec)
    e = sig[Q_RAD] - sig[Q_DES_RAD]
    plots, tag = f"{root}/plots", (f"{label} " if label else "")
    for j, jn in enumerate(record.joint_names):
        c = None if colour is None else _shade(colour, j)
        _series(rr, rec, f"{plots}/q/{jn}/q", t, sig[Q_RAD][:, j], f"{tag}q {jn}", c)
        _series(rr, rec, f"{plots}/q/{jn}/q_d", t, sig[Q_DES_RAD][:, j], f"{tag}q_d {jn}",
                None if c is None else [40, 40, 40])
        _series(rr, rec, f"{plots}/e/{jn}", t, e[:, j], f"{tag}e {jn}", c)
        _series(rr, rec, f"{plots}/tau/{jn}/tau", t, sig[TAU_CMD_NM][:, j], f"{tag}tau {jn}", c)
        for part, name in (("nominal", TAU_NOMINAL), ("switching", TAU_SWITCHING)):
            if ctrl(name) in sig:
                _series(rr, rec, f"{plots}/tau/{jn}/{part}", t, sig[ctrl(name)][:, j], f"{tag}{name} {jn}")
        if ctrl(S) in sig:
            _series(rr, rec, f"{plots}/s/{jn}", t, sig[ctrl(S)][:, j], f"{tag}s {jn}")
        for g in (KP, KI):
            if ctrl(g) in sig:
                _series(rr, rec, f"{plots}/gains/{jn}/{g}", t, sig[ctrl(g)][:, j], f"{tag}{g} {jn}")
        for k in other_signals(sig):
            name = law_name(k)
            _series(rr, rec, f"{plots}/signals/{name}/{jn}", t, sig[k][:, j], f"{tag}{name} {jn}", c)


def _write(path: Path, recording_id: str, title: str, bp, log) -> Path:
    """A recording built in memory by ``log(rr, rec)`` with blueprint ``bp``, written whole to ``path``."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("afismc", recording_id=recording_id)
    memory = rec.memory_recording()        # built in memory, then written whole by this process
    rr.send_blueprint(bp, make_active=True, make_default=True, recording=rec)
    rr.send_recording_name(title, recording=rec)
    log(rr, rec)
    rec.flush()
    data = memory.drain_as_bytes()
    rec.disconnect()
    with atomic(path) as tmp:
        tmp.write_bytes(data)
    with atomic(digest_path(path)) as tmp:          # Rerun's format has no checksum of its own
        tmp.write_text(hashlib.sha256(data).hexdigest() + "\n")
    return path


def digest_path(rrd: Path) -> Path:
    """``<name>.rrd.sha256``: the SHA-256 of an .rrd afismc wrote, which :func:`check_rrd` checks."""
    rrd = Path(rrd)
    return rrd.with_name(rrd.name + ".sha256")


def write_rrd(record: RunRecord, path: str | Path) -> Path:
    """Write the recording of ``record`` to ``path`` (no viewer needed)."""
    return _write(Path(path), record.recording_id, record.title, blueprint(record),
                  lambda rr, rec: _log_run(rr, rec, record))


def case_root(record: RunRecord) -> str:
    """The entity path of one run in a recording of several: ``/cases/<case>`` (the title's part
    after the experiment's name, with anything but letters, digits, - and _ as _)."""
    name = record.title.split("/", 1)[-1]
    return "/cases/" + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


def blueprint_many(records: list[RunRecord]):
    """Several runs: their arms side by side (one 3D view each) beside shared plots that overlay
    every run's error, torque and angles."""
    import rerun.blueprint as rrb

    views = []
    for r in records:
        root = case_root(r)
        views.append(rrb.Spatial3DView(origin=f"{root}/world", name=r.title, eye_controls=_eye(r),
                                       time_ranges=[rrb.VisibleTimeRange(
                                           TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                           end=rrb.TimeRangeBoundary.cursor_relative())]))
    roots = [case_root(r) for r in records]
    def every(paths):                # the same series of every run
        return [f"+ {root}/plots/{p}" for root, r in zip(roots, records) for jn in r.joint_names for p in paths(jn)]
    shared = [rrb.TimeSeriesView(origin="/cases", name="error e = q - q_d (rad), every case",
                                 contents=every(lambda jn: [f"e/{jn}"])),
              rrb.TimeSeriesView(origin="/cases", name="torque tau (N m), every case",
                                 contents=every(lambda jn: [f"tau/{jn}/tau"])),
              rrb.TimeSeriesView(origin="/cases", name="q and q_d (rad), every case",
                                 contents=every(lambda jn: [f"q/{jn}/q", f"q/{jn}/q_d"]))]
    arms = rrb.Grid(*views) if len(views) > 1 else views[0]
    return rrb.Blueprint(rrb.Horizontal(arms, rrb.Vertical(*shared), column_shares=[3, 2]),
                         rrb.TimePanel(timeline=TIMELINE, play_state="following"), collapse_panels=True)


def _eye(record: RunRecord):
    import rerun.blueprint as rrb

    pts = np.concatenate([record.signals[TIP_DES_M], record.signals[BODY_POS_M][0]])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    reach = max(float(np.linalg.norm(pts - centre, axis=1).max()), 0.1)
    return rrb.EyeControls3D(position=centre + reach * np.array([0.6, -2.6, 0.9]), look_target=centre,
                             eye_up=[0.0, 0.0, 1.0])


def write_rrd_many(records: list[RunRecord], path: str | Path, title: str) -> Path:
    """One recording of several runs, each under ``/cases/<title>`` (see :func:`blueprint_many`)."""
    if len({case_root(r) for r in records}) != len(records):
        raise ValueError("two runs with the same name in one view")
    rid = "afismc-" + hashlib.sha256(("|".join(r.title for r in records)).encode()).hexdigest()[:16]

    def log(rr, rec):
        for i, r in enumerate(records):
            _log_run(rr, rec, r, case_root(r), r.title.split("/", 1)[-1], CASE_COLOURS[i % len(CASE_COLOURS)])
    return _write(Path(path), rid, title, blueprint_many(records), log)


def rrd_from_mcap(mcap_path: str | Path, rrd_path: str | Path | None = None) -> tuple[Path, str]:
    """Rebuild a run's ``.rrd`` from its MCAP alone, every CRC checked; returns (path, what was read:
    "all N steps" or "N of M steps: cut off").  A corrupt file raises :class:`RecordError`."""
    mcap_path = Path(mcap_path)
    run = read_mcap(mcap_path, streaming=verify(mcap_path) == "cut off")
    n = len(run.t_s)
    if n == 0:
        raise RecordError(f"{mcap_path}: holds no whole step to draw")
    expected = run.metadata["afismc.run"].get("n_steps", "?")
    what = f"all {n} steps" if run.complete else f"{n} of {expected} steps: the file was cut off"
    return write_rrd(record_from_mcap(run, str(mcap_path)), rrd_path or mcap_path.with_suffix(".rrd")), what


RRD_MAGIC = b"RRF2"


def check_rrd(path: Path) -> None:
    """Refuse an .rrd that is empty, not a Rerun recording, cut or corrupt: its SHA-256 against the
    one afismc wrote beside it (:func:`digest_path`), and ``rerun rrd verify``, which decodes every
    message and the footer (for a recording of any origin); RecordError naming the file."""
    try:
        head = Path(path).read_bytes()[:4]
    except OSError as exc:
        raise RecordError(f"{path}: cannot read it: {exc.strerror}") from None
    if not head:
        raise RecordError(f"{path}: empty file, not a recording")
    if head != RRD_MAGIC:
        raise RecordError(f"{path}: not a Rerun recording (no RRF2 header)")
    import subprocess

    from afismc.logs.screenshot import rerun_executable

    digest = digest_path(path)
    if digest.exists():
        want = digest.read_text().strip()
        if hashlib.sha256(Path(path).read_bytes()).hexdigest() != want:
            raise RecordError(f"{path}: a damaged Rerun recording (its SHA-256 is not the one afismc wrote in "
                              f"{digest.name}); rebuild it from its MCAP with afismc rrd")
    try:                                        # Rerun's own reader decodes every message and the footer
        r = subprocess.run([rerun_executable(), "rrd", "verify", str(path)], capture_output=True, text=True,
                           timeout=120)
    except (FileNotFoundError, subprocess.TimeoutExpired) as exc:
        raise RecordError(f"{path}: cannot verify it with rerun rrd verify: {exc}") from None
    if r.returncode != 0:
        why = next((ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()), "verification failed")
        raise RecordError(f"{path}: a damaged Rerun recording ({why[:200]}); rebuild it from its MCAP with "
                          "afismc rrd")


class RerunSink:
    """Writes ``<case>.rrd`` when the case ends (a :class:`afismc.experiment.Sink`)."""

    def __init__(self, path: Path, experiment_name: str = ""):
        self.path = Path(path)
        self.experiment_name = experiment_name
        self.write_s = 0.0

    def open(self, case, plant, signal_names, context) -> None:
        self._plant = plant

    def write(self, k0, k1, t_s, signals) -> None:
        pass

    def close(self, result) -> None:
        """Write the recording, unless a signal cut the run: then Ctrl-C ends the command at once
        (building a recording takes seconds) and the MCAP, marked interrupted, holds every tick
        (``afismc view`` draws it)."""
        import time

        from afismc import interrupts

        t0 = time.perf_counter()
        if len(result.t_s) and interrupts.received() is None:
            write_rrd(record_from_result(result, self._plant, self.experiment_name), self.path)
            result.files["rrd"] = str(self.path)
        self.write_s += time.perf_counter() - t0
