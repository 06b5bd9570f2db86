"""Alembic environment for the twoterm results store (SQLite, PostgreSQL, any SQLAlchemy URL)."""

from alembic import context
from sqlalchemy import MetaData, engine_from_config, pool

from twoterm_cli.store.models import Base

config = context.config
target_metadata = Base.metadata


def _options(dialect: str) -> dict:
    # Batch mode (copy-and-move tables) is what SQLite's limited ALTER TABLE
    # needs; other servers alter in place. On SQLite the migrations run without
    # the models' naming convention: its databases keep the DDL they were
    # always created with (unnamed keys, as in tests/fixtures and every
    # existing file). Alembic takes constraint names from target_metadata, so
    # SQLite gets an empty one here: autogenerate a new revision against
    # PostgreSQL, where the names are part of the schema.
    sqlite = dialect == "sqlite"
    return dict(target_metadata=MetaData() if sqlite else target_metadata, render_as_batch=sqlite)


def run_migrations_offline() -> None:
    url = config.get_main_option("sqlalchemy.url")
    context.configure(url=url, literal_binds=True, **_options(url.split(":", 1)[0].split("+", 1)[0]))
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        # twoterm passes its own connection so pragmas, locks and the URL match the app's.
        context.configure(connection=connection, **_options(connection.dialect.name))
        with context.begin_transaction():
            context.run_migrations()
        return
    engine = engine_from_config(config.get_section(config.config_ini_section, {}), prefix="sqlalchemy.", poolclass=pool.NullPool)
    with engine.connect() as conn:
        context.configure(connection=conn, **_options(conn.dialect.name))
        with context.begin_transaction():
            context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
