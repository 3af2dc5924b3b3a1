"""Output files that are whole or absent: atomic writes, strict JSON, one writer per folder.

* :func:`atomic` gives a temporary path beside the target and renames it into place only when the
  writing finished; a failure removes it.  So a file under its final name is always complete.
* :func:`strict_json` writes JSON without NaN or Infinity (not JSON; Node's ``JSON.parse``
  refuses them): a non-finite number becomes ``null`` and its path is listed under
  ``"non_finite"`` with the reason.
* :class:`FolderLock` makes a second run into the same output folder refuse with the holder's
  pid, instead of both writing into one another's files.
* :func:`safe_name` turns a case name into a file stem; :func:`check_names` refuses names that
  are empty, too long for a file name, or that collide once made safe.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

from afismc.errors import ConfigError, OutputError

#: the longest case name (a file stem; file systems allow 255 bytes, with room for suffixes)
NAME_MAX = 120




def safe_name(name: str) -> str:
    """A case name as a file stem: 'AFISM+20%' -> 'AFISM+20pct'."""
    out = name.replace("%", "pct")
    return "".join(ch if ch.isalnum() or ch in "+-_." else "_" for ch in out)


def check_names(names, where: str) -> None:
    """Every name non-empty, at most NAME_MAX characters, and distinct once made a file stem."""
    stems: dict[str, str] = {}
    for name in names:
        if not name.strip():
            raise ConfigError(f"{where}: a case name must not be empty")
        if len(name) > NAME_MAX:
            raise ConfigError(f"{where}: case name {name[:40]!r}... is {len(name)} characters; allowed: at most "
                              f"{NAME_MAX} (it names the case's files)")
        stem = safe_name(name)
        if stem.startswith("."):
            raise ConfigError(f"{where}: case name {name!r} would make hidden files ({stem}); start it with a letter")
        if stem in stems:
            raise ConfigError(f"{where}: case names {stems[stem]!r} and {name!r} give the same file name {stem!r}; "
                              "rename one")
        stems[stem] = name


@contextlib.contextmanager
def atomic(path: Path):
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise OutputError(f"{path}: cannot write it: {exc.strerror or exc}") from exc
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(path: Path) -> None:
    with contextlib.suppress(OSError):
        path.unlink()


def write_text(path: Path, text: str) -> Path:
    with atomic(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _finite(obj, path: str, bad: list):
    if isinstance(obj, float) and not math.isfinite(obj):
        bad.append(path)
        return None
    if isinstance(obj, dict):
        return {k: _finite(v, f"{path}.{k}" if path else str(k), bad) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v, f"{path}[{i}]", bad) for i, v in enumerate(obj)]
    return obj


def strict_json(path: Path, data, default=None) -> Path:
    """Write ``data`` as strict JSON (non-finite numbers -> null, listed under "non_finite")."""
    plain = json.loads(json.dumps(data, default=default))          # numpy scalars and arrays resolved
    bad: list[str] = []
    clean = _finite(plain, "", bad)
    if bad and isinstance(clean, dict):
        clean["non_finite"] = {"paths": bad, "reason": "not a finite number (NaN or infinite); written as null"}
    return write_text(path, json.dumps(clean, indent=2, allow_nan=False))


def check_writable(folder: Path) -> None:
    """Create ``folder`` and check that a file can be written in it, before any work starts."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".afismc-write-test.{os.getpid()}"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write there: {exc.strerror or exc}") from exc


class FolderLock:
    """``<folder>/.afismc.lock`` holding this process's pid while a run writes into ``folder``."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / ".afismc.lock"
        self.held = False

    def __enter__(self) -> "FolderLock":
        check_writable(self.path.parent)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = self._holder()
                if pid is not None and _alive(pid):
                    raise OutputError(f"{self.path.parent}: another run (pid {pid}) is writing here; wait for it, "
                                      "or write elsewhere with --out") from None
                _unlink(self.path)                     # a dead holder's lock
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            self.held = True
            return self
        raise OutputError(f"{self.path}: cannot take the folder's lock")

    def _holder(self) -> int | None:
        try:
            return int(self.path.read_text().strip() or "0") or None
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc) -> None:
        if self.held and self._holder() == os.getpid():
            _unlink(self.path)
        self.held = False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
