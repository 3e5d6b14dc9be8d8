"""A private PostgreSQL server on loopback for the scale-out tests.

Started by the test itself (Debian's ``postgresql`` package; installed with apt-get when
missing), in a temporary data directory on a free port, and stopped afterwards. The
server refuses to run as root, so as root it runs as the ``postgres`` user.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import List, Optional

from tests.debian import apt_install


def _bin_dir() -> Optional[Path]:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def ensure_installed() -> Path:
    """The directory of initdb/pg_ctl, installing Debian's postgresql if needed."""
    bin_dir = _bin_dir()
    why = None
    if bin_dir is None:
        why = apt_install("postgresql")
        bin_dir = _bin_dir()
    if bin_dir is None:
        raise RuntimeError(f"PostgreSQL is not installed and could not be: {why}")
    return bin_dir


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresServer:
    """initdb + pg_ctl start/stop of a throw-away cluster."""

    def __init__(self) -> None:
        self.bin = ensure_installed()
        # Its own directory directly under /tmp: pytest's tmp_path sits below a 0700
        # directory the postgres user cannot enter.
        self.root = Path(tempfile.mkdtemp(prefix="dogzilla-pg-"))
        os.chmod(self.root, 0o755)
        self.data = self.root / "data"
        self.sock = self.root / "sock"
        self.port = _free_port()
        self.as_root = os.geteuid() == 0

    def _run(self, args: List[str]) -> subprocess.CompletedProcess:
        cmd = [str(self.bin / args[0])] + args[1:]
        if self.as_root:
            cmd = ["runuser", "-u", "postgres", "--"] + cmd
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stdout}\n{done.stderr}")
        return done

    def start(self) -> str:
        """Start the server and return a SQLAlchemy URL of a fresh database."""
        self.sock.mkdir(exist_ok=True)
        if self.as_root:
            shutil.chown(self.root, "postgres", "postgres")
            shutil.chown(self.sock, "postgres", "postgres")
        self._run(["initdb", "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8"])
        # Few connections on purpose: the tests need about a dozen (two workers with a
        # heartbeat thread each, the test, `study show`), so a leak fails here first.
        options = (
            f"-p {self.port} -k {self.sock} -c listen_addresses=127.0.0.1 -c max_connections=30"
        )
        log = str(self.root / "server.log")  # else the server holds our pipes open
        self._run(
            ["pg_ctl", "-D", str(self.data), "-l", log, "-o", options, "-w", "-t", "60", "start"]
        )
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    break
            except OSError:
                time.sleep(0.2)
        self._run(["createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "optuna"])
        return f"postgresql+psycopg2://postgres@127.0.0.1:{self.port}/optuna"

    def add_password_user(self, name: str, password: str, database: str) -> None:
        """A login role that must give ``password`` over TCP (the rest stays trusted),
        and a database it owns."""
        hba = self.data / "pg_hba.conf"
        rule = f"host all {name} 127.0.0.1/32 scram-sha-256\n"  # first matching line wins
        hba.write_text(rule + hba.read_text())
        psql = ["psql", "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "-d", "optuna"]
        self._run(psql + ["-c", f"CREATE ROLE {name} LOGIN PASSWORD '{password}'"])
        self._run(psql + ["-c", f"CREATE DATABASE {database} OWNER {name}"])
        self._run(["pg_ctl", "-D", str(self.data), "reload"])

    def stop(self) -> None:
        """Stop the server (fast shutdown); safe to call twice."""
        if (self.data / "postmaster.pid").exists():
            self._run(["pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "stop"])
        shutil.rmtree(self.root, ignore_errors=True)
