"""Who made a run: package versions, git commit, platform (the MCAP's provenance metadata)."""

from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata

from afismc.shipped import checkout_root


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """The commit of the afismc checkout the package is imported from, '+dirty' if modified;
    'installed' when the package is not a checkout (a wheel: its version says what it is, and a
    repository around the install is not afismc's); 'unknown' when git cannot tell.  git runs
    with ``--no-optional-locks``: recording a run never takes the checkout's index lock."""
    root = checkout_root()
    if root is None:
        return "installed"
    git = ["git", "--no-optional-locks", "-C", str(root)]
    try:
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


@functools.lru_cache(maxsize=1)
def provenance() -> dict[str, str]:
    return {
        "afismc_version": _version("afismc"),
        "mujoco_version": _version("mujoco"),
        "numpy_version": _version("numpy"),
        "scikit_fuzzy_version": _version("scikit-fuzzy"),
        "mcap_version": _version("mcap"),
        "rerun_sdk_version": _version("rerun-sdk"),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
        "git_commit": git_commit(),
    }
