"""Where the files afismc ships are: the robots' MJCF (``models/``) and the experiments
(``experiments/``).

In the repository both folders sit at the top level, beside the package; a built wheel carries
them inside it, as ``afismc/models`` and ``afismc/experiments`` (``pyproject.toml`` maps them
there with setuptools' ``package-dir``).  Each lookup tries the installed place first and the
checkout's second (an editable install imports the package from the checkout, where the folders
are beside it), so nothing depends on the working folder.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _shipped(name: str) -> Path:
    inside = _PACKAGE / name
    if inside.is_dir():
        return inside
    return _PACKAGE.parent / name


def package_dir() -> Path:
    """The installed package's own folder (``afismc/``)."""
    return _PACKAGE


def models_dir() -> Path:
    """The shipped robots' MJCF files (``models/``)."""
    return _shipped("models")


def experiments_dir() -> Path:
    """The shipped experiment files (``experiments/``)."""
    return _shipped("experiments")


def checkout_root() -> Path | None:
    """The repository this package is imported from, or None when it is installed (a wheel): the
    folder above the package when that folder is a git work tree holding this package's
    ``pyproject.toml`` (so a wheel installed inside someone else's repository is not taken for
    a checkout of afismc)."""
    root = _PACKAGE.parent
    try:
        is_ours = 'name = "afismc"' in (root / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        return None
    return root if is_ours and (root / ".git").exists() else None


def experiment_path(name_or_path: str | Path) -> Path:
    """An experiment named by a path (a file that exists, relative to the working folder) or by
    a shipped name (``ramp`` for ``experiments/ramp.toml``).  A name neither gives is returned as
    the path it is, so the loader's error names what the user typed."""
    p = Path(name_or_path)
    if p.exists() or p.suffix == ".toml" or len(p.parts) > 1:
        return p
    shipped = experiments_dir() / f"{p.name}.toml"
    return shipped if shipped.is_file() else p


def shipped_experiments() -> list[Path]:
    """Every shipped experiment file, by name."""
    return sorted(experiments_dir().glob("*.toml"))
