"""afismc: integral sliding mode control (ISMC) and its adaptive fuzzy version (AFISMC) for robot
manipulators, on a MuJoCo plant, reproducing Yitbark (2019)."""

import hashlib as _hashlib
import os as _os
import sys as _sys
from pathlib import Path as _Path

# The compiled kernels' thread pool.  OpenMP's threads spin for a while after each parallel
# region, which steals the cores from a batch's run threads in a Monte Carlo (measured: physics
# 1.6x slower); numba's own work-queue pool sleeps instead.  A NUMBA_THREADING_LAYER of the user's
# own overrides it.  Set in the environment, numba reads it when it is first imported (by the
# module that runs code), so importing afismc does not import numba (afismc --help starts fast),
# and processes started from here (Ray workers, tests) inherit it.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")


def _numba_cache_dir() -> str:
    """Where numba caches afismc's compiled functions: a folder named by a hash of every source
    file of the package.  Numba checks a cached function against its own file's time stamp only,
    not against the files of the functions it calls and compiled into itself, so an edit of
    ``fuzzy.py`` left ``pid.py``'s cached law running the old fuzzy kernel on the new tables
    (measured here: a nondeterministic torque).  One folder per version of the sources makes every
    cache entry match the code it was compiled from.  Under ``__pycache__`` in the package, or,
    when that cannot be written (a read-only install), under the user's cache folder, as numba's
    own fallback does."""
    root = _Path(__file__).resolve().parent
    digest = _hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    name = f"afismc-numba-{digest.hexdigest()[:16]}"
    pycache = root / "__pycache__"
    try:
        pycache.mkdir(exist_ok=True)
        writable = _os.access(pycache, _os.W_OK)
    except OSError:
        writable = False
    base = pycache if writable else _Path(_os.environ.get("XDG_CACHE_HOME", _Path.home() / ".cache")) / "afismc"
    return str(base / name)


# Set for numba in the environment before numba reads it (and inherited, with the same hash, by
# Ray workers of this tree), or in numba's config when the user imported numba first.  A folder
# of another afismc version in the environment (a parent process of another tree) is replaced; a
# NUMBA_CACHE_DIR of the user's own is kept.
_cache = _os.environ.get("NUMBA_CACHE_DIR", "")
if not _cache or _Path(_cache).name.startswith("afismc-numba-"):
    _os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    if "numba" in _sys.modules:
        _sys.modules["numba"].config.CACHE_DIR = _os.environ["NUMBA_CACHE_DIR"]

__version__ = "0.1.0"
