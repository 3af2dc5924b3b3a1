"""The files an MJCF model reads: itself, what it ``<include>``s, and the assets it names.

A study's fingerprint holds the SHA-256 of each (:func:`afismc.studies.sweep.file_digests`), so a
table made with one version of a user's arm is never resumed or grown with another.  Written
here because MuJoCo resolves these paths only while it compiles (``MjSpec`` keeps an asset's
name, not the file it came from): the rule is MuJoCo's own, an ``<include file>`` relative to
the including file, an asset's ``file`` relative to ``<compiler meshdir / texturedir>`` (or
``assetdir``) under the model's folder.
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
            if el.tag in _ASSET_DIRS and file:
                sub = dirs.get(_ASSET_DIRS[el.tag]) or dirs.get("assetdir") or ""
                asset = (path.parent / sub / file).resolve()
                if asset not in assets:
                    assets.append(asset)
    return models + assets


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
