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
import secrets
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


def exclusive_temp(path: Path) -> Path:
    """A new, empty temporary file beside ``path``, its name unique to this process and call
    (``.<name>.<pid>.<random>.partial``), created with ``O_EXCL | O_NOFOLLOW``: a file or link
    planted under a temporary name is never written through."""
    path = Path(path)
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_NOFOLLOW, 0o644))
            return tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"{path}: cannot write beside it: {exc.strerror or exc}") from exc
    raise OutputError(f"{path}: cannot find a free temporary name beside it")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic(path: Path):
    """Yield a new temporary path beside ``path`` (:func:`exclusive_temp`); when the block
    succeeds, flush it to disk and rename it to ``path``; on failure remove it."""
    path = Path(path)
    tmp = exclusive_temp(path)
    try:
        yield tmp
        _fsync(tmp)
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


def _numpy(x):
    """numpy scalars and arrays as JSON values (json's ``default``)."""
    if hasattr(x, "tolist") and hasattr(x, "dtype"):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def strict_json(path: Path, data, default=_numpy) -> Path:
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
    """``<folder>/.afismc.lock``, held with ``flock`` while a run writes into ``folder``.

    The kernel holds the lock (``fcntl.flock``, exclusive, non-blocking), so it cannot race and
    dies with its process: no stale lock to guess about, no pid to trust.  The file carries the
    holder's pid only for the refusal's message.  ``fcntl`` directly rather than ``filelock``,
    whose Unix lock truncates the file on every attempt and so erases the holder's pid.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / ".afismc.lock"
        self.held = False
        self._fd: int | None = None

    def __enter__(self) -> "FolderLock":
        import fcntl

        check_writable(self.path.parent)
        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot open the folder's lock: {exc.strerror or exc}") from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.read(fd, 32).decode("ascii", "replace").strip()
                os.close(fd)
                raise OutputError(f"{self.path.parent}: another run (pid {pid or 'unknown'}) is writing here; wait "
                                  "for it, or write elsewhere with --out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path, follow_symlinks=False).st_ino
            except FileNotFoundError:
                same = False
            if not same:                     # the holder removed the file as we opened it: take the new one
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            self._fd, self.held = fd, True
            return self
        raise OutputError(f"{self.path}: cannot take the folder's lock (it keeps being replaced)")

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            _unlink(self.path)              # removed while held: a competitor then opens a new file
            os.close(self._fd)
        self._fd, self.held = None, False
