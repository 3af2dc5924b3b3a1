"""The files an MJCF model (or a URDF) reads: itself, what it ``<include>``s, and the assets it names.

A study's fingerprint holds the SHA-256 of each (:func:`afismc.studies.sweep.file_digests`), so a
table made with one version of a user's arm is never resumed or grown with another.  Written
here because MuJoCo resolves these paths only while it compiles (``MjSpec`` keeps an asset's
name, not the file it came from): the rule is MuJoCo's own, an ``<include file>`` relative to
the including file, an asset's ``file`` (a URDF mesh's ``filename``) relative to ``<compiler
meshdir / texturedir>`` (or ``assetdir``) under the model's folder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

#: elements whose ``file`` attribute names an asset, and the compiler directory it is under
_ASSET_DIRS = {"mesh": "meshdir", "skin": "meshdir", "hfield": "assetdir", "texture": "texturedir"}


def mjcf_files(path: Path) -> list[Path]:
    """``path`` and every file it reads, resolved, in a fixed order (the model files, then the
    assets); files that cannot be read or parsed are listed as named (MuJoCo refuses them when
    the model is built)."""
    path = Path(path).resolve()
    models: list[Path] = []
    roots: list = []
    _includes(path, models, roots)
    dirs: dict[str, str] = {}                # <compiler> is global: the merged model's
    for root in roots:
        for comp in root.iter("compiler"):
            dirs.update({k: comp.get(k) for k in ("meshdir", "texturedir", "assetdir") if comp.get(k)})
    assets: list[Path] = []
    for root in roots:
        for el in root.iter():
            file = el.get("file")
            if root.tag == "robot" and el.tag == "mesh" and el.get("filename"):
                file = el.get("filename")           # a URDF's mesh: relative to the URDF (or meshdir)
                if file.startswith("package:/"):
                    assets.append(package_file(file, path))
                    continue
            if el.tag in _ASSET_DIRS and file:
                sub = dirs.get(_ASSET_DIRS[el.tag]) or dirs.get("assetdir") or ""
                asset = (path.parent / sub / file).resolve()
                if asset not in assets:
                    assets.append(asset)
    return models + assets


def package_file(file: str, urdf: Path) -> Path:
    """A URDF's ``package://<package>/<rest>`` mesh as a file: ``<rest>`` under the nearest folder
    above ``urdf`` named ``<package>`` (how ROS lays a package out, and how PyPI's URDF packages
    ship them), else under the URDF's own folder (MuJoCo then names the file it cannot open).
    Written here because MuJoCo's URDF parser reads ``package://`` as a relative path; resolved
    the same for the plant and for a study's fingerprint."""
    package, _, rest = file.removeprefix("package://").removeprefix("package:/").partition("/")
    for folder in Path(urdf).resolve().parents:
        if folder.name == package and (folder / rest).exists():
            return folder / rest
    return Path(urdf).resolve().parent / rest


def _includes(path: Path, out: list[Path], roots: list) -> None:
    if path in out:
        return
    out.append(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return
    roots.append(root)
    for el in root.iter("include"):
        file = el.get("file")
        if file:
            _includes((path.parent / file).resolve(), out, roots)
