"""The port's lock file: the UUCP name and content, stale files, a folder without rights."""

from __future__ import annotations

import os

import pytest

from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.portlock import PortLock, lock_file_name
from dogzilla_gait.errors import LinkError


def test_lock_file_names_follow_the_uucp_convention(tmp_path, emulator):
    assert lock_file_name("/dev/ttyAMA0") == "LCK..ttyAMA0"
    # /dev/serial0 on the Pi is a symlink to the UART: both names must give one lock file
    link = tmp_path / "serial0"
    link.symlink_to(emulator.path)
    number = emulator.path.rsplit("/", 1)[1]
    assert lock_file_name(str(link)) == lock_file_name(emulator.path) == f"LCK..pts_{number}"


def test_a_lock_through_a_symlink_refuses_the_device_itself(tmp_path, emulator):
    link = tmp_path / "serial0"
    link.symlink_to(emulator.path)
    with Dogzilla(str(link), handle_signals=False):
        with pytest.raises(LinkError, match="in use by PID"):
            Dogzilla(emulator.path, handle_signals=False)


def test_a_garbled_lock_file_is_stale(lock_dir, emulator):
    lock = lock_dir / lock_file_name(emulator.path)
    lock.write_text("not a pid\n")
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        assert dog.read_battery() == 80
        assert lock.read_text() == f"{os.getpid():10d}\n"


def test_a_lock_file_of_a_live_other_process_names_it_and_the_file(lock_dir, emulator):
    lock = lock_dir / lock_file_name(emulator.path)
    lock.write_text(f"{1:10d}\n")  # PID 1 is always running
    with pytest.raises(LinkError) as info:
        Dogzilla(emulator.path, handle_signals=False)
    assert "in use by PID 1" in info.value.cause and str(lock) in info.value.fix
    assert emulator.received == []


def test_without_a_writable_lock_folder_the_port_is_still_locked_with_flock(tmp_path, emulator):
    missing = tmp_path / "no-such-folder"
    lock = PortLock(emulator.path, str(missing))
    lock.acquire()
    assert not lock.held and "no lock file" in lock.note
    with Dogzilla(emulator.path, handle_signals=False, lock_dir=str(missing)):
        with pytest.raises(LinkError, match="in use by"):  # flock, from /proc/locks
            Dogzilla(emulator.path, handle_signals=False, lock_dir=str(missing))
