import numpy as np
import pytest

from twoterm_cli.filter import Box, BoxWorld


def pair_world(payload_center, w=0.02, s=0.025, n_modules=1, spacing=0.2):
    """A payload box above n modules laid along y, each a pair of busbars split along x."""
    t = (0.004, 0.01, 0.005)
    modules = [
        (Box((-s - t[0], m * spacing, 0.0), t), Box((s + t[0], m * spacing, 0.0), t)) for m in range(n_modules)
    ]
    return BoxWorld(Box(tuple(payload_center), (w, 0.015, 0.04)), modules)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# -- PostgreSQL (tests/_postgres.py) ------------------------------------------------

@pytest.fixture(scope="session")
def postgres_server():
    """A throwaway PostgreSQL cluster for the whole session; skips only where no server binaries can be had."""
    from _postgres import NoPostgres, PostgresServer

    try:
        server = PostgresServer()
    except NoPostgres as exc:
        pytest.skip(f"no PostgreSQL server binaries here and none could be installed: {exc}")
    yield server
    server.stop()


@pytest.fixture
def pg_url(postgres_server):
    """The URL of a new, empty PostgreSQL database."""
    return postgres_server.new_database()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """A new, empty results database on each backend: a SQLite file path or a PostgreSQL URL."""
    if request.param == "sqlite":
        return str(tmp_path / "t.db")
    return request.getfixturevalue("postgres_server").new_database()


# -- Hypothesis: `--hypothesis-profile=battery` runs tests/test_hostile_files.py's larger battery -------------------------

from hypothesis import HealthCheck as _HC, settings as _hsettings  # noqa: E402

_hsettings.register_profile("battery", max_examples=2000, deadline=None,
                            suppress_health_check=[_HC.function_scoped_fixture, _HC.too_slow])
