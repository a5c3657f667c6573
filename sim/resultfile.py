"""Result files that are never lost and never passed off as complete.

Every file a command writes goes through here:

* :class:`StreamedFile` — a long result (a run's time series, a teleop log) is written to
  ``NAME.partial`` beside the target as it is produced, flushed at least every second, and
  closed by an end-of-file line (:data:`END_LINE`) and a rename to ``NAME`` when the producer
  finishes.  An interrupted run leaves ``NAME.partial`` without that line, and an existing
  ``NAME`` from an earlier run is untouched: a partial result never replaces a complete one.
* :func:`write_atomic` — a small result written whole (TOML, JSON, PNG): a temporary file in
  the same folder, then one rename.
* :func:`require_complete` — what every reader of ours calls: a file without the end line is
  refused as incomplete, whatever its name.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from .errors import InputError

END_LINE = "# squidctl: end of file"
PARTIAL_SUFFIX = ".partial"


def _cannot_write(path, exc: OSError) -> InputError:
    return InputError(f"{path}: cannot write ({exc.strerror or exc})")


class StreamedFile:
    """A text file streamed to ``PATH.partial`` and renamed to ``PATH`` by :meth:`commit`.

    As a context manager it commits when the block ends normally and leaves the partial file
    (no end line) when it ends with any exception, KeyboardInterrupt included."""

    def __init__(self, path: str | Path, flush_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        if self.path.is_dir():
            raise InputError(f"{self.path}: is a folder, not a file")
        try:
            self._file = self.partial.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        self._clock = clock
        self._flush_s = flush_s
        self._last_flush = clock()
        self.committed = False

    @property
    def stream(self):
        """The open text stream (for csv.writer); call :meth:`tick` after writing to it."""
        return self._file

    def write(self, text: str) -> None:
        self._file.write(text)
        self.tick()

    def tick(self) -> None:
        """Flush if a second has passed since the last flush (a crash loses ≤ 1 s)."""
        now = self._clock()
        if now - self._last_flush >= self._flush_s:
            self._file.flush()
            self._last_flush = now

    def commit(self) -> Path:
        """End line, fsync, rename over ``PATH``: the result is complete."""
        if self.committed:
            return self.path
        self._file.write(END_LINE + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        try:
            os.replace(self.partial, self.path)
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        self.committed = True
        return self.path

    def abort(self) -> None:
        """Stop writing: the partial file stays as evidence, without the end line."""
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> StreamedFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write a small file whole: a temporary file beside it, then one rename."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, temp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode("utf-8") if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, path)
    except OSError as exc:
        Path(temp).unlink(missing_ok=True)
        raise _cannot_write(path, exc) from None
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise
    return path


def check_png_path(path: str | Path, option: str = "--plot") -> Path:
    """A figure's file name, checked before any work is done: a ``.png`` name in a folder
    that exists (``--plot adir`` used to say "written to adir" and write ``adir.png``)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder; give a file name ending in .png")
    if path.suffix.lower() != ".png":
        raise InputError(f"{option} {path}: figures are PNG; give a file name ending in .png")
    if not path.parent.is_dir() and str(path.parent):
        raise InputError(f"{option} {path}: no folder {path.parent}")
    return path


def save_figure(fig, path: str | Path, dpi: int) -> Path:
    """``fig.savefig`` as PNG through :func:`write_atomic` (the name checked first)."""
    import io

    path = check_png_path(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, format="png")
    return write_atomic(path, buffer.getvalue())


def read_text(path: str | Path, what: str) -> str:
    """A text file we read, as one clear error for a missing, unreadable or binary file."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a {what}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file (byte {exc.start} is not UTF-8): expected "
                         f"a {what}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def require_complete(path: str | Path, text: str, what: str) -> str:
    """``text`` without its end line, or :class:`InputError` if the end line is missing
    (the run that wrote it was interrupted, or it is ``NAME.partial``)."""
    body = text.rstrip("\n")
    if not body.endswith(END_LINE):
        raise InputError(f"{path}: incomplete {what}: the run that wrote it did not finish "
                         f"(no '{END_LINE}' line)")
    return body[: -len(END_LINE)]
