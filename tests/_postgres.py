"""A throwaway PostgreSQL server for the tests: found or installed, started in a temporary directory, removed after.

The server's binaries are looked for in /usr/lib/postgresql/*/bin (Debian's
layout) and on PATH; where none exist and the tests run as root on a machine
with apt-get (CI), ``apt-get install -y postgresql`` installs them. initdb and
the server refuse to run as root, so as root they run as the ``postgres``
user the package creates (or a dedicated ``twoterm-pg`` user made here), in a
temporary directory that user owns. The cluster listens on 127.0.0.1 at a free
port with trust authentication and no durability (fsync off): nothing in it
outlives the session. Only when no binaries can be had at all do the tests
that need it skip, saying why.
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

PG_USER = "twoterm"  # the cluster's superuser (a role inside the server, not a system user)
_SYSTEM_USER = "twoterm-pg"


class NoPostgres(Exception):
    """No PostgreSQL server binaries are present or installable here."""


def _version(path: str) -> tuple:
    part = Path(path).parent.name
    return tuple(int(x) for x in part.split(".") if x.isdigit()) or (0,)


def find_bin_dir() -> Path | None:
    """Return the newest PostgreSQL bin directory holding initdb, pg_ctl and postgres, or None."""
    dirs = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=_version, reverse=True)
    for d in dirs:
        if all((Path(d) / b).exists() for b in ("initdb", "pg_ctl", "postgres")):
            return Path(d)
    initdb = shutil.which("initdb")
    if initdb:
        d = Path(os.path.realpath(initdb)).parent
        if all((d / b).exists() for b in ("pg_ctl", "postgres")):
            return d
    return None


def _install() -> str | None:
    """Install the server with apt-get (root only); return why not, or None when it worked."""
    if os.geteuid() != 0:
        return "not root, so apt-get install postgresql is not possible"
    if not shutil.which("apt-get"):
        return "no apt-get to install postgresql with"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", "-q", "--no-install-recommends", "postgresql"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        # A fresh machine may have no package lists yet.
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, timeout=900)
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    last = (r.stderr.strip().splitlines() or ["no message"])[-1]
    return None if r.returncode == 0 else f"apt-get install postgresql failed: {last}"


def _run_as() -> pwd.struct_passwd | None:
    """Return the unprivileged user to run the server as when we are root (None: run as ourselves)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", _SYSTEM_USER):
        try:
            return pwd.getpwnam(name)
        except KeyError:
            pass
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", _SYSTEM_USER],
                   check=True, capture_output=True)
    return pwd.getpwnam(_SYSTEM_USER)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """A running throwaway cluster; :meth:`new_database` hands each test its own empty database."""

    def __init__(self) -> None:
        bindir = find_bin_dir()
        if bindir is None:
            why = _install()
            bindir = find_bin_dir()
            if bindir is None:
                raise NoPostgres(why or "postgresql installed but no initdb found")
        self.bindir = bindir
        self.user = _run_as()
        self.dir = Path(tempfile.mkdtemp(prefix="twoterm-pg-"))
        if self.user is not None:
            os.chown(self.dir, self.user.pw_uid, self.user.pw_gid)
        self.data = self.dir / "data"
        self.port = _free_port()
        self._count = itertools.count()
        self._run("initdb", "-D", str(self.data), "-U", PG_USER, "--auth=trust", "-E", "UTF8", "--no-locale", "--no-sync")
        opts = (f"-c listen_addresses=127.0.0.1 -c port={self.port} -c unix_socket_directories={self.dir}"
                " -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=150")
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.dir / "log"), "-o", opts, "-w", "-t", "60", "start")

    def _run(self, binary: str, *args: str) -> None:
        kw = {}
        if self.user is not None:
            # Not root: initdb and postgres refuse to run with root's privileges.
            kw = dict(user=self.user.pw_uid, group=self.user.pw_gid, extra_groups=[])
        r = subprocess.run([str(self.bindir / binary), *args], capture_output=True, text=True, timeout=120, cwd=self.dir, **kw)
        if r.returncode != 0:
            log = (self.dir / "log").read_text() if (self.dir / "log").exists() else ""
            raise RuntimeError(f"{binary} failed ({r.returncode}): {r.stderr.strip()} {log[-2000:]}")

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://{PG_USER}@127.0.0.1:{self.port}/{database}"

    def new_database(self, prefix: str = "t") -> str:
        """Create an empty database and return its SQLAlchemy URL."""
        import psycopg

        name = f"{prefix}_{os.getpid()}_{next(self._count)}"
        with psycopg.connect(host="127.0.0.1", port=self.port, user=PG_USER, dbname="postgres", autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        try:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        except (RuntimeError, subprocess.TimeoutExpired):
            pass
        for _ in range(50):
            try:
                shutil.rmtree(self.dir)
                return
            except OSError:
                time.sleep(0.1)
