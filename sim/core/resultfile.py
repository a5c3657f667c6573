"""Result files that are never lost and never passed off as complete.

Every file a command writes goes through here:

* :class:`StreamedFile` — a long result (a run's time series, a teleop log) is written to
  ``NAME.partial`` beside the target as it is produced, flushed at least every second, and
  closed by an end-of-file line (:data:`END_LINE`) and a rename to ``NAME`` when the producer
  finishes.  An interrupted run leaves ``NAME.partial`` without that line, and an existing
  ``NAME`` from an earlier run is untouched: a partial result never replaces a complete one.
* :func:`write_atomic` — a small result written whole (TOML, JSON, PNG): a temporary file in
  the same folder, then one rename.
* A path that is not a regular file (``/dev/null``, a FIFO) is written through, never
  replaced; every file gets the mode the user's umask gives a new file.
* :func:`require_complete` — what every reader of ours calls: a file without the end line is
  refused as incomplete, whatever its name.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

from sim.core.errors import InputError, SquidError

END_LINE = "# squidctl: end of file"
PARTIAL_SUFFIX = ".partial"


# a full disk (or quota) is the machine's state, not a bad input: exit 1, not 2
_FULL = (errno.ENOSPC, errno.EDQUOT)


def _cannot_write(path, exc: OSError) -> SquidError:
    """One line for a write that failed: :class:`SquidError` (exit 1) for a full disk,
    :class:`InputError` (exit 2) for a path that cannot be written."""
    cls = SquidError if exc.errno in _FULL else InputError
    return cls(f"{path}: cannot write ({exc.strerror or exc})")


def new_file_mode() -> int:
    """The mode a new file gets from ``open()`` under this process's umask (0644 under 022):
    what every result file is given, whether it was written directly or through a
    temporary file (``mkstemp`` would make it 0600)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _target(path: Path) -> tuple[Path, bool]:
    """Where a result for ``path`` goes and whether it is written *through* (no partial file,
    no rename): a device, a FIFO or a socket the path names (``/dev/null``, ``/dev/stdout``, a
    named pipe) is written into, never replaced by a regular file.  A symbolic link to a
    regular file is followed, so the link stays and its target is replaced."""
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return path, False
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    if stat.S_ISREG(mode):
        return (Path(os.path.realpath(path)) if path.is_symlink() else path), False
    return path, True


_UNFINISHED: list[StreamedFile] = []  # opened in this process and not committed


def left_partial() -> list[Path]:
    """The ``NAME.partial`` files this process started and did not finish that exist (what
    an interrupted command names)."""
    return [f.partial for f in _UNFINISHED if f.partial is not None and f.partial.exists()]


class StreamedFile:
    """A text file streamed to ``PATH.partial`` and renamed to ``PATH`` by :meth:`commit`.

    As a context manager it commits when the block ends normally and leaves the partial file
    (no end line) when it ends with any exception, KeyboardInterrupt included.

    A ``PATH`` that is not a regular file (a device such as ``/dev/null``, a FIFO) is written
    through: the rows and the end line go straight into it and nothing is renamed over it.
    A failed write (a full disk) raises one :class:`SquidError`/:class:`InputError` naming
    ``PATH``, from any method."""

    def __init__(self, path: str | Path, flush_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic, end_line: bool = True):
        self.path = Path(path)
        self._end = END_LINE + "\n" if end_line else ""  # False: a JSON file ends itself
        self._target, self.through = _target(self.path)
        self.partial = (None if self.through
                        else self._target.with_name(self._target.name + PARTIAL_SUFFIX))
        try:
            self._file = open(self.path if self.through else self.partial, "w", newline="",
                              encoding="utf-8")
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        self._clock = clock
        self._flush_s = flush_s
        self._last_flush = clock()
        self.committed = False
        _UNFINISHED.append(self)

    @property
    def stream(self):
        """The open text stream (for csv.writer, np.savetxt); call :meth:`tick` after
        writing to it.  A failed write raises the same one-line error as :meth:`write`."""
        return _Guarded(self._file, self.path)

    def write(self, text: str) -> None:
        try:
            self._file.write(text)
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        self.tick()

    def tick(self) -> None:
        """Flush if a second has passed since the last flush (a crash loses ≤ 1 s)."""
        now = self._clock()
        if now - self._last_flush >= self._flush_s:
            try:
                self._file.flush()
            except OSError as exc:
                raise _cannot_write(self.path, exc) from None
            self._last_flush = now

    def commit(self) -> Path:
        """End line, fsync, rename over ``PATH``: the result is complete."""
        if self.committed:
            return self.path
        try:
            self._file.write(self._end)
            self._file.flush()
            if not self.through:
                os.fsync(self._file.fileno())
            self._file.close()
            if not self.through:
                os.replace(self.partial, self._target)
        except OSError as exc:
            self.abort()
            raise _cannot_write(self.path, exc) from None
        self.committed = True
        _UNFINISHED.remove(self)
        return self.path

    def abort(self) -> None:
        """Stop writing: the partial file stays as evidence, without the end line."""
        if not self._file.closed:
            try:
                self._file.close()  # flushes what it can
            except OSError:
                pass  # the write that failed has been reported; closing must not hide it

    def __enter__(self) -> StreamedFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


class _Guarded:
    """A text stream whose failed writes name the result file (a full disk: exit 1)."""

    def __init__(self, file, path: Path):
        self._file = file
        self._path = path

    def write(self, text: str) -> int:
        try:
            return self._file.write(text)
        except OSError as exc:
            raise _cannot_write(self._path, exc) from None

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as exc:
            raise _cannot_write(self._path, exc) from None

    def __getattr__(self, name):
        return getattr(self._file, name)


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write a small file whole: a temporary file beside it (given the mode ``open()`` would,
    :func:`new_file_mode`), then one rename.  A device or FIFO is written through."""
    path = Path(path)
    target, through = _target(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    if through:
        try:
            with open(path, "wb") as handle:
                handle.write(payload)
        except OSError as exc:
            raise _cannot_write(path, exc) from None
        return path
    folder = target.parent if str(target.parent) else Path(".")
    try:
        fd, temp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        os.fchmod(fd, new_file_mode())
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, target)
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


def read_toml(path, what: str) -> dict:
    """Parse a TOML file; every failure is one InputError naming the file.

    ``what`` says which kind of file was expected ("parameter file", "scenario file", ...)."""
    text = read_text(Path(path), what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: malformed TOML ({exc})") from None
    except RecursionError:  # tomllib recurses per nested array or inline table
        raise InputError(f"{path}: malformed TOML (arrays or tables nested too deeply)") from None
