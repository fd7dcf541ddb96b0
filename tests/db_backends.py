"""Fixtures that run the database tests on both backends: a SQLite file and a real PostgreSQL
server started for the session (:mod:`tests.postgres_server`).

``db_backend`` is ``"sqlite"`` or ``"postgresql"``; ``new_db(name)`` gives a fresh, empty
database target of that backend (a file path or a URL), the same one for the same name within
a test; ``db`` is an open, empty ``GestureDB`` on ``new_db("db")``. Without a PostgreSQL to
start, the ``postgresql`` cases fail: set ``VHAND_TEST_POSTGRES=0`` to skip them on a machine
that has none.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from tests.postgres_server import LocalPostgres

BACKENDS = ("sqlite", "postgresql")
OPT_OUT_ENV = "VHAND_TEST_POSTGRES"


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[LocalPostgres]:
    if os.environ.get(OPT_OUT_ENV) == "0":
        pytest.skip(f"PostgreSQL tests turned off ({OPT_OUT_ENV}=0)")
    server = LocalPostgres()
    yield server
    server.stop()


@pytest.fixture(scope="session", params=BACKENDS)
def db_backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def fresh_target(backend: str, folder: Path, request: pytest.FixtureRequest, name: str) -> str:
    """A new, empty database of ``backend``: a file in ``folder`` or a new server database."""
    if backend == "sqlite":
        return str(folder / f"{name}.sqlite")
    server: LocalPostgres = request.getfixturevalue("postgres_server")
    return server.new_database()


@pytest.fixture
def new_db(db_backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> Callable[[str], str]:
    made: dict[str, str] = {}

    def make(name: str = "db") -> str:
        if name not in made:
            made[name] = fresh_target(db_backend, tmp_path, request, name)
        return made[name]

    return make


@pytest.fixture
def db(new_db: Callable[[str], str]) -> Iterator[Any]:
    """An open, empty (unseeded) gesture database of the backend under test (``new_db("db")``);
    a module that needs another kind defines its own ``db``."""
    from vhand_live.db import GestureDB

    store = GestureDB.open(new_db("db"), seed=False)
    yield store
    store.close()


def raw_execute(target: str, statements: Sequence[tuple[str, Sequence[Any]]]) -> None:
    """Run SQL on a database directly through its driver, bypassing vhand-live (``?`` marks);
    schema statements are translated for PostgreSQL as the store's migrations are."""
    if "://" not in target:
        conn = sqlite3.connect(target)
        for sql, params in statements:
            conn.execute(sql, params)
        conn.commit()
        conn.close()
        return
    import psycopg

    from vhand_live.db.postgres_backend import postgres_ddl

    with psycopg.connect(target) as pg:
        for sql, params in statements:
            text = (
                postgres_ddl(sql) if sql.lstrip().upper().startswith(("CREATE", "ALTER")) else sql
            )
            pg.execute(text.replace("?", "%s"), params or None)
