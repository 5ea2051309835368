"""How every file of a run, league or study directory is stored: whole, checked, locked.

- A file is written whole or not at all (:func:`atomic_write`: a tmp file, then ``os.replace``),
  so a kill never leaves half of it; :func:`write_csv` writes a whole CSV so.
- Checkpoints, actor files and opponent files are ``torch.save`` archives (:func:`save_archive`):
  zip files that carry a CRC-32 of every member. :func:`load_archive` checks every CRC before it
  reads anything, so a flipped byte is refused instead of trained on, and reads weights only
  (tensors and plain values), so a file with pickled code in it is refused instead of run.
- A directory is written by one process at a time (:class:`DirLock`), and refused in one line
  where it cannot be written (:func:`writable_dir`).

Each refusal is a :class:`RunDirError`, one line that names the file, what is wrong and what to do.
"""

from __future__ import annotations

import csv
import io
import os
import pickle
import tempfile
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
from filelock import FileLock, Timeout


class RunDirError(ValueError):
    """A run directory, or a file in it, that cannot be used as asked; exit code 2."""


class DamagedFileError(RunDirError):
    """A file that is not what it should be: truncated, emptied, altered or foreign."""


class RefusedFileError(DamagedFileError):
    """An archive that holds pickled objects other than tensors and plain values: code, never run."""


class RunBusy(RunDirError):
    """Another process holds the directory's lock."""

def atomic_write(path: Path, data: bytes) -> None:
    """Write a tmp file, then os.replace it: a kill never leaves half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> Path:
    """A whole CSV of ``rows`` under a header of ``columns`` (missing cells empty), written atomically."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, columns)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, text.getvalue().encode())
    return path


def save_archive(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` into a zip archive with a CRC-32 per member, written atomically."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write(Path(path), buffer.getvalue())


def verify_archive(path: Path, remedy: str) -> None:
    """Refuse a file that is not an intact ``torch.save`` archive (every member's CRC checked)."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, ValueError) as err:
        raise DamagedFileError(f"{path} is damaged: not a complete torch archive ({err}); {remedy}") from None
    if bad is not None:
        raise DamagedFileError(f"{path} is damaged: the checksum of its member {bad!r} does not match its "
                               f"content; {remedy}")


def load_archive(path: Path, remedy: str | None = None) -> Any:
    """``torch.load(weights_only=True)`` of a file that :func:`verify_archive` passed: tensors and plain
    values only, so that loading never runs code from the file; DamagedFileError otherwise."""
    path = Path(path)
    remedy = remedy or f"delete {path.parent} to start that run from nothing"
    verify_archive(path, remedy)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:  # weights-only loading met a global: code, not data
        raise RefusedFileError(f"{path}: refused: it holds pickled objects other than tensors and plain values, "
                               f"which could run code ({str(err).splitlines()[-1].strip()[:200]}); {remedy}"
                               ) from None
    except Exception as err:  # an intact archive that torch still cannot read: not ours
        raise DamagedFileError(f"{path} is not readable ({type(err).__name__}: {str(err).splitlines()[0]}); "
                               f"{remedy}") from None


class DirLock:
    """An exclusive lock of a directory (``filelock``: ``flock`` on POSIX, released when its holder
    dies), taken without waiting: :class:`RunBusy` if another holds it."""

    def __init__(self, path: Path, what: str):
        self.lock, self.what = FileLock(path, timeout=0), what

    def __enter__(self) -> DirLock:
        try:
            self.lock.acquire()
        except Timeout:
            raise RunBusy(f"{self.what} is in use by another process ({self.lock.lock_file} is locked); wait for it "
                          f"to finish, or stop it") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self.lock.release()


def writable_dir(path: str | Path) -> Path:
    """``path`` as a directory this process can write (made if missing); RunDirError in one line if not."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RunDirError(f"cannot write to {path}: it exists and is not a directory") from None
    except OSError as err:
        raise RunDirError(f"cannot write to {path}: {err.strerror or err}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise RunDirError(f"cannot write to {path}: not writable (read-only file system or no permission)")
    return path


def writable_file(path: str | Path) -> Path:
    """``path`` as a file that this process can write, checked before any work that ends in writing it: not
    a directory, in a directory that it can write (made if missing) and in which a new file can be made;
    RunDirError in one line if not. The last is tried with a file that is removed at once, since where no
    file can be made (``/proc``) ``os.access`` still says yes to root."""
    path = Path(path)
    if path.is_dir():
        raise RunDirError(f"cannot write to {path}: it is a directory; give a file name")
    folder = writable_dir(path.parent)
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{path.name}.", suffix=".probe"):
            pass
    except OSError as err:
        raise RunDirError(f"cannot write to {path}: {err.strerror or err}") from None
    return path
