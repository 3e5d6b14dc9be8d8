"""Opening an Optuna storage: every way it fails is one line naming the cause.

The fix must differ from the URL the user typed (a new user's first PostgreSQL URL failed
with the suggestion to use that very URL). Failures that need a live server (no such
database, a refused password) are in tests/scale/test_storage_urls.py.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train.storage import make_storage, safe_url
from tests import blocking
from tests.train.conftest import TINY_SEARCH, cli, write_yaml


def closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def refusal(url: str) -> ConfigError:
    with pytest.raises(ConfigError) as err:
        make_storage(url, 60, None, 0)
    error = err.value
    assert "\n" not in error.cause and url not in error.fix
    return error


def test_the_password_is_hidden():
    assert safe_url("postgresql://me:secret@db/x") == "postgresql://me:***@db/x"


@pytest.mark.parametrize("scheme", ["postgresql", "postgresql+psycopg2"])
def test_nothing_listening_is_called_refused(scheme):
    port = closed_port()
    error = refusal(f"{scheme}://postgres@127.0.0.1:{port}/gaits")
    assert error.cause.endswith(f": nothing accepts connections at 127.0.0.1:{port}")
    assert "start PostgreSQL on 127.0.0.1" in error.fix


def test_an_unknown_host_is_called_unknown():
    error = refusal("postgresql://postgres@no-such-host.invalid/gaits")
    assert "host name no-such-host.invalid is not known" in error.cause


def test_an_unknown_scheme_names_the_scheme():
    error = refusal("mysq://me@db/gaits")
    assert "mysq:// is no database SQLAlchemy knows" in error.cause
    assert "postgresql://USER@HOST/DB" in error.fix
    old_alias = refusal("postgres://me@db/gaits")  # SQLAlchemy 1.4 dropped this spelling
    assert "postgresql://" in old_alias.fix


def test_a_url_that_does_not_parse_keeps_its_password_hidden():
    error = refusal("postgresql://me:secret@db:port/gaits")
    assert "secret" not in error.cause and "me:***@db:port/gaits" in error.cause


def test_storage_in_a_missing_folder_says_so(tmp_path):
    error = refusal(f"sqlite:///{tmp_path}/no/such/dir/x.db")
    assert "unable to open database file" in error.cause
    assert "folder exists" in error.fix


def test_a_missing_driver_is_named_with_what_to_install(tmp_path):
    """psycopg (3) is what SQLAlchemy takes for a plain postgresql:// URL."""
    url = f"postgresql://postgres@127.0.0.1:{closed_port()}/gaits"
    result = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "study", "show", "--storage", url, "--study", "s"],
        capture_output=True,
        text=True,
        env=blocking.blocked_env(tmp_path, ("psycopg",)),
        timeout=120,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    error, fix = result.stderr.strip().splitlines()
    assert error.endswith(
        "its database driver psycopg is not installed"
        " (SQLAlchemy opens postgresql:// URLs with psycopg 3)"
    )
    assert fix == (
        "  fix: pip install 'psycopg[binary]' (part of the train extra: pip install '.[train]')"
    )


def test_a_search_whose_storage_refuses_it_leaves_no_folder(tmp_path):
    config = write_yaml(tmp_path / "search.yaml", TINY_SEARCH)
    out = tmp_path / "runs" / "s1"
    url = f"postgresql://postgres@127.0.0.1:{closed_port()}/gaits"
    args = ("search", "--config", str(config), "--out", str(out), "--storage", url)
    first = cli(*args, "--no-progress", check=False)
    assert first.returncode == 2 and "nothing accepts connections" in first.stderr
    assert not out.exists() and not out.parent.exists()
    # the retry is not refused for a folder the failure left behind
    again = cli(*args, "--no-progress", check=False)
    assert "exists already" not in again.stderr and "nothing accepts" in again.stderr
