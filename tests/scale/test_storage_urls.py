"""Storage URLs as the README writes them, against a real PostgreSQL server.

``postgresql://USER@HOST/DB`` without a driver suffix is what SQLAlchemy 2 opens with
psycopg 3: a search and ``study show`` must work with it, and every refusal of the server
(no such database, no such user, a wrong password) must be one line naming that cause,
with a fix that is not the URL the user typed.
"""

from __future__ import annotations

import pytest

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train.storage import make_storage
from tests.scale.postgres import PostgresServer
from tests.train.conftest import TINY_SEARCH, cli, write_yaml

pytestmark = pytest.mark.postgres


@pytest.fixture(scope="module")
def server():
    pg = PostgresServer()
    try:
        pg.start()
        pg.add_password_user("walker", "right-password", database="walkers")
        yield pg
    finally:
        pg.stop()


def url_of(server, user="postgres", database="optuna", password=None, driver=""):
    auth = user if password is None else f"{user}:{password}"
    return f"postgresql{driver}://{auth}@127.0.0.1:{server.port}/{database}"


def test_a_plain_postgresql_url_runs_a_search_and_shows_it(server, tmp_path):
    from sqlalchemy.engine import make_url

    url = url_of(server)
    assert make_url(url).get_dialect().driver == "psycopg"  # SQLAlchemy's default: psycopg 3
    config = write_yaml(tmp_path / "search.yaml", dict(TINY_SEARCH, eval=dict(
        TINY_SEARCH["eval"], target_speeds_mps=[0.1])))  # fmt: skip
    out = tmp_path / "out"
    cli("search", "--config", str(config), "--out", str(out), "--storage", url,
        "--study", "plain", "--trials", "2", "--no-progress")  # fmt: skip
    shown = cli("study", "show", "--storage", url, "--study", "plain")
    row = next(line for line in shown.stdout.splitlines() if line.startswith("plain-v0.100"))
    assert row.split()[1:3] == ["0.100", "2"]  # speed, completed trials
    assert "ExperimentalWarning" not in shown.stderr


def test_the_psycopg2_spelling_still_opens(server):
    storage = make_storage(url_of(server, driver="+psycopg2"), 60, None, 0)
    assert storage.engine.dialect.driver == "psycopg2"
    storage.engine.dispose()


def refusal(url: str) -> ConfigError:
    with pytest.raises(ConfigError) as err:
        make_storage(url, 60, None, 0)
    assert "\n" not in err.value.cause and url not in err.value.fix
    return err.value


def test_a_missing_database_says_create_it(server):
    error = refusal(url_of(server, database="gaits"))
    assert error.cause.endswith(f"the server at 127.0.0.1:{server.port} has no database gaits")
    assert error.fix == "create it once on that server: createdb gaits"


def test_a_wrong_password_is_called_a_wrong_password(server):
    for password in (None, "wrong-password"):  # none given, and a wrong one
        error = refusal(url_of(server, user="walker", password=password))
        assert error.cause.endswith(
            f"the server at 127.0.0.1:{server.port} refused the password of user walker"
        )
        assert "PASSWORD" in error.fix and "~/.pgpass" in error.fix
    right = url_of(server, user="walker", password="right-password", database="walkers")
    make_storage(right, 60, None, 0).engine.dispose()  # the same user with its password gets in


def test_a_database_the_user_may_not_use_says_so(server):
    # walker may log in (right password) but owns nothing in postgres' database
    error = refusal(url_of(server, user="walker", password="right-password"))
    assert f"user walker may not use database optuna at 127.0.0.1:{server.port}" in error.cause
    assert "permission denied" in error.cause
    assert "createdb -O walker NAME" in error.fix


def test_an_unknown_user_is_named(server):
    error = refusal(url_of(server, user="nobody"))
    assert error.cause.endswith(f"the server at 127.0.0.1:{server.port} has no user nobody")
    assert "createuser nobody" in error.fix
