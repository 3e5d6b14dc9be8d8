"""Optuna RDB storage: opening it, and saying in one line why it would not open.

A storage URL is SQLAlchemy's: ``sqlite:///PATH`` for one machine, ``postgresql://USER@HOST/DB``
for a study shared by many. SQLAlchemy 2 opens a plain ``postgresql://`` URL with psycopg 3
(``psycopg[binary]``, in the train extra); ``postgresql+psycopg2://`` picks psycopg2.
A failure (no driver, nothing listening, a refused password, no such database) becomes a
:class:`ConfigError` naming that cause, with a fix other than the URL that failed.
"""

from __future__ import annotations

import re
import time
import warnings
from typing import Any, Dict, Optional, Tuple

from dogzilla_gait.errors import ConfigError

STORAGE_ATTEMPTS = 6

# What pip installs for a DB-API module SQLAlchemy could not import.
DRIVER_PACKAGES = {"psycopg": "psycopg[binary]", "psycopg2": "psycopg2-binary"}


def make_storage(
    url: str, heartbeat_interval_s: int, grace_period_s: Optional[int], max_retry: int
) -> Any:
    """An RDB storage with heartbeats and retry of trials whose worker died.

    Raises:
        ConfigError: the storage cannot be opened (see :func:`storage_error`).
    """
    import optuna
    import sqlalchemy.exc

    engine_kwargs: Dict[str, Any] = {}
    if url.startswith("sqlite"):
        engine_kwargs["connect_args"] = {"timeout": 60}  # several local workers may wait
    for attempt in range(STORAGE_ATTEMPTS):
        try:
            with warnings.catch_warnings():
                # Heartbeats are "experimental" in Optuna; they are what multi-worker runs
                # need, and a user can do nothing about the warning.
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(
                    url,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval_s,
                    grace_period=grace_period_s,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                        max_retry=max_retry
                    ),
                )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as exc:
            # Workers started together on a fresh database race to create Optuna's
            # tables (PostgreSQL: "duplicate key ... pg_type_typname_nsp_index"); the
            # loser finds them made on its next try. A missing privilege stays missing.
            error: Exception = exc
            if "permission denied" in str(exc).lower():
                break
            time.sleep(0.2 * (attempt + 1))
        except Exception as exc:  # bad URL, missing driver, unreachable server
            error = exc
            break
    raise storage_error(url, error) from None


def fail_stale_trials(study: Any) -> None:
    """Fail the study's trials whose worker stopped beating (Optuna's, without its warning)."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


def _driver_message(error: BaseException, limit: int = 300) -> str:
    """The driver's own words, on one line (without SQLAlchemy's background link)."""
    orig = getattr(error, "orig", None) or error
    lines = [line.strip() for line in str(orig).splitlines()]
    text = " ".join(line for line in lines if line and not line.startswith("(Background on"))
    text = text or type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _missing_driver(module: str) -> Tuple[str, str]:
    package = DRIVER_PACKAGES.get(module, module)
    cause = f"its database driver {module} is not installed"
    fix = f"pip install '{package}'"
    if module == "psycopg":
        cause += " (SQLAlchemy opens postgresql:// URLs with psycopg 3)"
        fix += " (part of the train extra: pip install '.[train]')"
    return cause, fix


# libpq's refusals (psycopg 2 and 3): the phrases that name one (in its lower-cased message),
# and its cause and fix; the first row whose phrase is in the message wins. The texts are
# formatted with the URL's host, where (host:port), user and database, and the message.
SERVER_FAILURES: Tuple[Tuple[Tuple[str, ...], str, str], ...] = (
    (
        ("connection refused",),
        "nothing accepts connections at {where}",
        "start PostgreSQL on {host} and let it listen on that port (listen_addresses,"
        " port in postgresql.conf), or correct the host and port in the URL",
    ),
    (
        ("password authentication failed", "no password supplied"),
        "the server at {where} refused the password of user {user}",
        "give {user}'s password in the URL (postgresql://{user}:PASSWORD@{host}/"
        "{database}) or in ~/.pgpass",
    ),
    (
        ('role "{user}" does not exist',),
        "the server at {where} has no user {user}",
        "create the user on the server (createuser {user}), or name an existing one",
    ),
    (
        ("authentication failed", "no pg_hba.conf entry"),
        "the server at {where} does not let user {user} in from this machine",
        "allow it in the server's pg_hba.conf for database {database} and this host",
    ),
    (
        ('database "{database}" does not exist',),
        "the server at {where} has no database {database}",
        "create it once on that server: createdb {database}",
    ),
    (
        ("resolve host", "translate host name"),
        "the host name {host} is not known here",
        "correct the host in the URL (a name this machine resolves, or an IP address)",
    ),
    (
        ("permission denied",),  # logged in, but Optuna may not make or use its tables
        "user {user} may not use database {database} at {where} ({message})",
        "on the server, make a database {user} owns (createdb -O {user} NAME) and name"
        " it in the URL, or grant {user} the rights on the tables of {database}",
    ),
    (
        ("too many clients", "too many connections"),
        "the server at {where} has no free connection",
        "stop idle clients or raise max_connections in postgresql.conf",
    ),
    (
        ("timeout", "timed out"),
        "no answer from {where}",
        "check that the server is up and that no firewall drops the port",
    ),
)


def _server_failure(url: str, message: str) -> Tuple[str, str]:
    """Cause and fix of a server-side refusal, from libpq's message (:data:`SERVER_FAILURES`)."""
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    host = parsed.host or "localhost"
    names = {
        "host": host,
        "where": f"{host}:{parsed.port or 5432}",
        "user": parsed.username or "(your login name)",
        "database": parsed.database or "(the user's name)",
        "message": message,
    }
    text = message.lower()
    for phrases, cause, fix in SERVER_FAILURES:
        if any(phrase.format(**names) in text for phrase in phrases):
            return cause.format(**names), fix.format(**names)
    return message, "check that the database server is running and reachable from this machine"


def storage_error(url: str, error: BaseException) -> ConfigError:
    """The one-line ConfigError of a storage that would not open.

    Args:
        url: the storage URL (its password is hidden in the message).
        error: what Optuna or SQLAlchemy raised.
    """
    import sqlalchemy.exc

    if not isinstance(error, sqlalchemy.exc.SQLAlchemyError) and error.__cause__ is not None:
        error = error.__cause__  # Optuna wraps SQLAlchemy's errors (and ImportError) in its own
    if isinstance(error, ModuleNotFoundError) and error.name:
        cause, fix = _missing_driver(error.name.split(".")[0])
    elif isinstance(error, sqlalchemy.exc.NoSuchModuleError):
        scheme = url.split(":", 1)[0]
        cause = f"{scheme}:// is no database SQLAlchemy knows"
        fix = "use sqlite:///PATH/search.db or postgresql://USER@HOST/DB"
        if scheme == "postgres":  # the alias SQLAlchemy 1.4 dropped; Heroku-style URLs use it
            fix = "spell the scheme postgresql:// (SQLAlchemy has no postgres:// alias)"
    elif isinstance(error, sqlalchemy.exc.ArgumentError):
        cause = f"it is not a database URL ({_driver_message(error)})"
        fix = "use sqlite:///PATH/search.db or postgresql://USER@HOST/DB"
    elif isinstance(error, sqlalchemy.exc.OperationalError) and url.startswith("sqlite"):
        cause = _driver_message(error)
        fix = "check that the database file's folder exists and is writable"
    elif isinstance(error, sqlalchemy.exc.OperationalError) or "permission denied" in str(error):
        cause, fix = _server_failure(url, _driver_message(error))
    else:
        cause = f"{type(error).__name__}: {_driver_message(error)}"
        fix = "use sqlite:///PATH/search.db or postgresql://USER@HOST/DB"
    return ConfigError(f"cannot open Optuna storage {safe_url(url)}: {cause}", fix)


def safe_url(url: str) -> str:
    """The URL with any password hidden (for logs and run.json)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # not a URL SQLAlchemy parses: hide what sits where a password would
        return re.sub(r"(//[^:@/]*):[^@/]*@", r"\1:***@", url)
