"""Writing an output folder under faults: one writer at a time, a full disk, signals.

Every command that writes a folder (convert, export, eval / compare, monitor, plan, pull --out, demo) does
its writing inside `writing(OUT)`, which gives three guarantees on top of the commands' own staging:
- One writer per output: an exclusive `flock` on `<parent>/.<name>.lock`, taken before anything is written
  (staging folders included). A second writer fails at once with OutputBusyError naming OUT and the
  holder's pid. The kernel drops the lock when its process ends however it ends (kill -9 too), so a lock
  is never stale; the file itself is removed on release and reused when a killed run left it.
- A full disk is an ordinary error: ENOSPC, EDQUOT or EFBIG raised anywhere inside (directly, or wrapped by
  pyarrow, safetensors, PyAV or a worker process) becomes DiskFullError naming OUT, the file being written,
  the free space and what the output had reached; the staging folder is removed first. `check_free_space`
  turns an estimate of the need into the same error before any work.
- Signals: `signals_as_interrupt()` (around every `depth-wm` command) makes SIGTERM and SIGHUP raise
  Interrupted, a KeyboardInterrupt, exactly where SIGINT would, so the same `finally` blocks remove the
  staging folders; `writing` names OUT in it and the CLI exits with 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import inspect
import os
import shutil
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

from lerobot_depth_wm.common.errors import DepthWMError

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
# The same errors when a library reports them as text (pyarrow's OSError without errno, SafetensorError, ...).
DISK_FULL_TEXTS = {os.strerror(e): e for e in DISK_FULL_ERRNOS}
FORWARDED_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class OutputBusyError(DepthWMError):
    """Another process holds the output's lock (it is writing there now)."""


class DiskFullError(DepthWMError):
    """The output's filesystem is full (or a quota / file-size limit was hit)."""


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP: the command stops as after Ctrl-C. `message` says what was left behind."""

    def __init__(self, signum: int = signal.SIGINT, message: str | None = None):
        super().__init__(signum)
        self.signum, self.message = signum, message

    def __str__(self) -> str:
        return self.message or f"interrupted by {signal.Signals(self.signum).name}."


# ----------------------------------------------------------------------------------------------- sizes
def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def _existing(path: Path) -> Path:
    path = Path(path).absolute()
    return next(p for p in (path, *path.parents) if p.exists())


def free_bytes(path: str | Path) -> int:
    """Bytes an unprivileged writer may still use on the filesystem that holds (or will hold) `path`."""
    st = os.statvfs(_existing(Path(path)))
    return st.f_bavail * st.f_frsize


def tree_bytes(path: str | Path) -> int:
    """Total size of the files under `path` (0 when it does not exist)."""
    path = Path(path)
    if path.is_file():
        return path.stat().st_size
    total = 0
    for dirpath, _, files in os.walk(path):
        for name in files:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(dirpath, name)).st_size
    return total


def check_free_space(out: str | Path, needed: int, what: str = "output") -> None:
    """Raise DiskFullError now, before any work, when `needed` bytes (an estimate) are not free at `out`."""
    free = free_bytes(out)
    if free < needed:
        raise DiskFullError(
            f"{what} {Path(out).absolute()}: not enough free space: {human_bytes(free)} free on that filesystem, "
            f"about {human_bytes(needed)} needed. Free space or choose an output on another disk; nothing was written."
        )


# ----------------------------------------------------------------------------------------------- full disk
def disk_full_cause(exc: BaseException) -> tuple[int, str | None] | None:
    """(errno, file name or None) when `exc` or anything in its cause / context chain is a full-disk error."""
    seen, todo = set(), [exc]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS:
            return e.errno, e.filename
        text = str(e)
        for strerror, code in DISK_FULL_TEXTS.items():
            if strerror in text:
                return code, getattr(e, "filename", None)
        todo += [e.__cause__, e.__context__]
    return None


# ----------------------------------------------------------------------------------------------- the lock
_HELD: dict[str, int] = {}  # lock path -> nesting depth in this process (a command may nest its own writes)


def lock_path(out: str | Path) -> Path:
    """`<parent>/.<name>.lock`, beside the `.<name>.partial` staging folder (symlinks resolved, so two
    spellings of one folder share one lock)."""
    out = Path(out).resolve()
    return out.parent / f".{out.name}.lock"


def _holder(path: Path) -> str:
    with contextlib.suppress(OSError, UnicodeDecodeError):
        pid, _, command = path.read_text().strip().partition(" ")
        if pid:
            return f"pid {pid}" + (f", `{command}`" if command else "")
    return "pid unknown"


COMMAND: str | None = None  # what holds a lock, for the second writer's message (set by depth-wm's main)


def _command() -> str:
    if COMMAND:
        return COMMAND
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"
    return " ".join([name, *[a for a in sys.argv[1:2] if not a.startswith("-")]])


def _make_parents(folder: Path) -> list[Path]:
    """Create `folder` and missing ancestors; return those created, deepest first."""
    created = []
    for p in (folder, *folder.parents):
        if p.exists():
            break
        created.append(p)
    folder.mkdir(parents=True, exist_ok=True)
    return created


def _acquire(path: Path, out: Path, what: str, command: str) -> int:
    """Open and flock `path` (non-blocking); the locked fd. Errors are one-line DepthWMErrors."""
    fd = None
    try:
        while True:  # the file may be removed by its releasing holder between our open and our flock: retry
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise OutputBusyError(
                    f"{what} {out} is being written by another process ({_holder(path)}). Wait for it to finish or "
                    "choose another output; nothing was written."
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
            fd = None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {command}\n".encode())
        return fd
    except BaseException as err:
        if fd is not None:
            os.close(fd)
        if not isinstance(err, OSError):
            raise
        if err.errno in DISK_FULL_ERRNOS:
            raise DiskFullError(f"{what} {out}: no space left to create its lock file {path} "
                                f"({human_bytes(free_bytes(path.parent))} free). Free space; nothing was written.") from err
        raise DepthWMError(f"{what} {out}: cannot create its lock file {path} ({err.strerror}). Choose a writable "
                           "folder; nothing was written.") from err


@contextlib.contextmanager
def output_lock(out: str | Path, what: str = "output", command: str | None = None) -> Iterator[Path]:
    """Hold the exclusive lock of output folder `out` (OutputBusyError at once if another process has it).

    Re-entrant within a process. Folders created for the lock file are removed again if left empty.
    """
    out = Path(out).absolute()
    path = lock_path(out)
    key = str(path)
    if _HELD.get(key):
        _HELD[key] += 1
        try:
            yield path
        finally:
            _HELD[key] -= 1
        return
    try:
        created = _make_parents(path.parent)
    except OSError as err:
        raise DepthWMError(f"{what} {out}: cannot create {path.parent} ({err.strerror}). Choose a writable folder; "
                           "nothing was written.") from err
    try:
        fd = _acquire(path, out, what, command or _command())
        _HELD[key] = 1
        try:
            yield path
        finally:
            del _HELD[key]
            with contextlib.suppress(OSError):
                os.unlink(path)  # while still locked: a waiter that opened it sees another inode and retries
            os.close(fd)  # releases the flock
    finally:
        for folder in created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if still empty (nothing was written)


# ----------------------------------------------------------------------------------------------- writing
class Output:
    """The folder a `writing` block publishes: `require(n)` checks (and remembers) the space it needs."""

    def __init__(self, path: Path, what: str):
        self.path, self.what = path, what
        self.free_at_start = free_bytes(path)
        self.needed: int | None = None

    def require(self, needed: int) -> None:
        """DiskFullError now, before any work, unless about `needed` bytes are free (an estimate)."""
        self.needed = int(needed)
        check_free_space(self.path, self.needed, self.what)

    def full_disk_error(self, code: int, filename: str | None) -> DiskFullError:
        where = f" writing {filename}" if filename else ""
        if code == errno.EFBIG:
            return DiskFullError(
                f"{self.what} {self.path}: {os.strerror(code)}{where}: a file-size limit (`ulimit -f`) or the "
                "filesystem's largest file was reached. Raise the limit or choose an output on another filesystem; the "
                "partial output was removed and nothing was written there."
            )
        estimate = f"; about {human_bytes(self.needed)} were estimated" if self.needed else ""
        return DiskFullError(
            f"{self.what} {self.path}: {os.strerror(code)}{where}. It needs more than the "
            f"{human_bytes(self.free_at_start)} that were free when it started{estimate}; "
            f"{human_bytes(free_bytes(self.path))} is free now that the partial output was removed. Free space or "
            "choose an output on another disk; nothing was written there."
        )


@contextlib.contextmanager
def writing(out: str | Path, *, what: str = "output", staging: str | Path | None = None,
            command: str | None = None) -> Iterator[Output]:
    """Write output folder `out` under its lock; a full disk and signals become one-line errors.

    Args:
        out: the folder the command publishes.
        what: how the user named it (a flag such as "--root"), for the messages.
        staging: the hidden folder the command builds `out` in; removed on any failure before the error
            is reported (the command's own clean-up does the same; this also covers a full disk).
    Yields:
        an Output, whose `require(bytes)` is the free-space check before the work starts.
    """
    out = Path(out).absolute()
    with output_lock(out, what, command):
        output = Output(out, what)
        try:
            yield output
        except BaseException as err:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)
            full = disk_full_cause(err) if isinstance(err, Exception) and not isinstance(err, DiskFullError) else None
            if full is not None:
                raise output.full_disk_error(*full) from err
            if isinstance(err, KeyboardInterrupt):
                signum = None if getattr(err, "message", None) else getattr(err, "signum", signal.SIGINT)
            else:  # a signal whose Interrupted a C extension turned into another error (numpy mid-import does)
                signum = signal_fired()
            if signum is not None:
                raise Interrupted(signum, f"interrupted by {signal.Signals(signum).name} while writing {what} {out}; "
                                          "the partial output was removed and nothing was written there.") from None
            raise


def writes_output(argument: str, *, what: str = "output"):
    """Decorator: run the function inside `writing(<its argument named `argument`>)`."""

    def decorate(fn):
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            out = signature.bind(*args, **kwargs).arguments[argument]
            with writing(out, what=what):
                return fn(*args, **kwargs)

        return wrapper

    return decorate


# ----------------------------------------------------------------------------------------------- signals
_FIRED: list[int] = []  # the signal `signals_as_interrupt` raised Interrupted for, while it is active


def signal_fired() -> int | None:
    """The signal `signals_as_interrupt` turned into Interrupted during this command, if any. An error raised
    after it is that interruption: the Interrupted may have been swallowed where it landed (a C extension's
    import turns it into an ImportError) and only its consequence reached the caller."""
    return _FIRED[0] if _FIRED else None


@contextlib.contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """SIGTERM and SIGHUP (and SIGINT) raise Interrupted in the main thread, once: a second signal during
    the clean-up that follows is ignored so the clean-up finishes. Signals set to be ignored (nohup) stay
    ignored. Outside the main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _FIRED.clear()

    def handler(signum, frame):
        if _FIRED:
            return
        _FIRED.append(signum)
        raise Interrupted(signum)

    previous = {}
    for sig in (signal.SIGINT, *FORWARDED_SIGNALS):
        current = signal.getsignal(sig)
        if current in (signal.SIG_DFL, signal.default_int_handler):
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        _FIRED.clear()
