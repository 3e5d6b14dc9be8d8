"""One program on the robot's port at a time: a UUCP lock file, and who holds the port.

Two locks guard a device path (``/dev/ttyAMA0``, ``/dev/pts/N``):

- the lock file ``LCK..<device>`` in ``/var/lock`` (the UUCP / FHS convention that
  minicom, screen, picocom and ModemManager honour): created atomically with
  ``O_CREAT | O_EXCL`` and holding the owner's PID as ten ASCII digits and a newline.
  A lock file whose PID is no longer running is stale and removed. The directory is
  ``$DOGZILLA_LOCK_DIR`` when set (tests), else ``/var/lock``; when it is missing or not
  writable the port is still opened exclusively (below) and :attr:`PortLock.note` says so;
- the open port itself, locked with ``flock`` by pyserial's ``exclusive=True`` (an
  advisory lock: it keeps out every program that asks for it, this one included).

Neither keeps out a program that opens the port without asking (DOGZILLALib, the vendor's
library, does not lock): :func:`other_users` names the processes that have the device open,
so the user can be warned.

Where the OS can tell, a refusal names the process that holds the port: the PID in the lock
file, the owner of the ``flock`` in ``/proc/locks``, or the processes whose ``/proc/PID/fd``
point at the device; ``/proc/PID/cmdline`` gives its command line.
"""

from __future__ import annotations

import errno
import os
from typing import List, Optional, Set

from dogzilla_gait.errors import LinkError

LOCK_DIR_ENV = "DOGZILLA_LOCK_DIR"
DEFAULT_LOCK_DIR = "/var/lock"
_OWN: Set[str] = set()  # lock files this process holds (a second driver in it is refused too)


def is_device_path(port: str) -> bool:
    """True for a device path; False for a pyserial URL (``loop://``, ``socket://``...)."""
    return "://" not in port


def lock_file_name(device: str) -> str:
    """``LCK..ttyAMA0`` for ``/dev/ttyAMA0`` (``/dev/serial0`` resolved first), and
    ``LCK..pts_3`` for ``/dev/pts/3``."""
    real = os.path.realpath(device)
    rel = real[len("/dev/") :] if real.startswith("/dev/") else real.lstrip("/")
    return "LCK.." + rel.replace("/", "_")


def command_line(pid: int) -> str:
    """The command line of a running process (``/proc/PID/cmdline``), or ``""``."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            raw = handle.read()
    except OSError:
        return ""
    return raw.replace(b"\0", b" ").decode("utf-8", errors="replace").strip()


def describe(pid: int) -> str:
    """``PID 123 (python -m dogzilla_gait deploy ...)``."""
    cmd = command_line(pid)
    if len(cmd) > 120:
        cmd = cmd[:117] + "..."
    return f"PID {pid} ({cmd})" if cmd else f"PID {pid}"


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # running, owned by another user
        return True
    return True


def other_users(device: str) -> List[int]:
    """PIDs of the other processes that have ``device`` open (``/proc/*/fd``)."""
    real = os.path.realpath(device)
    own = os.getpid()
    found: List[int] = []
    try:
        pids = [int(name) for name in os.listdir("/proc") if name.isdigit()]
    except OSError:
        return found
    for pid in pids:
        if pid == own:
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue  # gone, or not ours to look at
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") == real:
                    found.append(pid)
                    break
            except OSError:
                continue
    return found


def flock_holder(device: str) -> Optional[int]:
    """PID of the process holding a ``flock`` on ``device`` (``/proc/locks``), or None."""
    try:
        st = os.stat(device)
        with open("/proc/locks", encoding="ascii", errors="replace") as handle:
            lines = handle.read().splitlines()
    except OSError:
        return None
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in lines:
        fields = line.split()
        # "1: FLOCK  ADVISORY  WRITE 1234 00:05:3 0 EOF" ("->" marks a waiter)
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[2] != "->":
            if fields[5] == dev and fields[4].isdigit() and int(fields[4]) != os.getpid():
                return int(fields[4])
    return None


def busy_error(port: str, holder: str, lock_file: str = "") -> LinkError:
    """The refusal: the port is in use by ``holder`` (named in ``lock_file``, if given)."""
    fix = "wait until that program has finished, or stop it; one program drives the robot"
    if lock_file:  # a PID reused by an unrelated program keeps a dead deploy's lock alive
        fix += f" (if that program does not use the port, remove {lock_file})"
    return LinkError(f"{port} is in use by {holder}; nothing was sent", fix)


class PortLock:
    """The lock file of one device path.

    Args:
        device: the device path.
        lock_dir: directory of the lock file (default ``$DOGZILLA_LOCK_DIR`` or /var/lock).
    """

    def __init__(self, device: str, lock_dir: Optional[str] = None) -> None:
        self.device = device
        self.lock_dir = lock_dir or os.environ.get(LOCK_DIR_ENV) or DEFAULT_LOCK_DIR
        self.path = os.path.join(self.lock_dir, lock_file_name(device))
        self.held = False
        self.note = ""

    def acquire(self) -> None:
        """Create the lock file, removing a stale one.

        Raises:
            LinkError: a running process holds the lock (it is named).
        """
        for _ in range(3):  # a stale file removed, then a race lost: give up after three
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                pid = self._owner()
                if pid is not None and (_alive(pid) if pid != os.getpid() else self.path in _OWN):
                    raise busy_error(self.device, describe(pid), self.path) from None
                self._remove_stale()
                continue
            except OSError as exc:
                if exc.errno in (errno.EACCES, errno.EPERM, errno.ENOENT, errno.EROFS):
                    self.note = f"no lock file ({self.lock_dir}: {exc.strerror})"
                    return
                raise
            try:
                os.write(fd, b"%10d\n" % os.getpid())
            finally:
                os.close(fd)
            self.held = True
            _OWN.add(self.path)
            return
        raise busy_error(self.device, f"another process (lock file {self.path})")

    def release(self) -> None:
        """Remove the lock file if this object created it."""
        if not self.held:
            return
        self.held = False
        _OWN.discard(self.path)
        if self._owner() == os.getpid():
            try:
                os.unlink(self.path)
            except OSError:
                pass

    def _owner(self) -> Optional[int]:
        try:
            with open(self.path, "rb") as handle:
                text = handle.read(64).decode("ascii", errors="replace").strip()
        except OSError:
            return None
        return int(text) if text.isdigit() else None

    def _remove_stale(self) -> None:
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise LinkError(
                f"cannot remove the stale lock file {self.path}: {exc.strerror}",
                f"remove it by hand (sudo rm {self.path}) after checking no program uses the port",
            ) from None
