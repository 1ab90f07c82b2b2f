"""A throwaway PostgreSQL cluster for the tests that need a real one (Debian's package).

The cluster lives in a temporary folder, listens on a free local port and is stopped at
the end of the session. As root it runs as the ``postgres`` user (the server refuses
root). Without the binaries the tests are skipped, unless NAHACO_REQUIRE_SERVICES is set
(as .ci/run sets it): then they fail, saying what is missing.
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

import pytest


def _binary(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


def _missing(what: str):
    if os.environ.get("NAHACO_REQUIRE_SERVICES"):
        pytest.fail(f"{what} (install Debian's postgresql package; .ci/run does)")
    pytest.skip(what)


class Cluster:
    def __init__(self):
        initdb, pg_ctl = _binary("initdb"), _binary("pg_ctl")
        if initdb is None or pg_ctl is None:
            _missing("PostgreSQL's initdb and pg_ctl are not installed")
        self.pg_ctl = pg_ctl
        self.root = Path(tempfile.mkdtemp(prefix="nahaco-pg-"))
        self.data = self.root / "data"
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            self.as_user = ["runuser", "-u", "postgres", "--"]
            self.root.chmod(0o755)
            shutil.chown(self.root, "postgres")
        self._run([initdb, "-D", str(self.data), "-U", "nahaco", "--auth=trust", "-E", "UTF8", "--no-sync"])
        self._run([pg_ctl, "-D", str(self.data), "-l", str(self.root / "log"), "-w", "-t", "30", "start", "-o",
                   f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off "
                   "-c max_connections=100"])
        self.url = f"postgresql://nahaco@127.0.0.1:{self.port}/postgres"

    def _run(self, cmd: list[str]) -> None:
        out = subprocess.run(self.as_user + cmd, capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {out.stdout}{out.stderr}")

    def fresh_database(self) -> str:
        """A new empty database of the cluster, as a connection URL."""
        import psycopg

        name = f"t{int(time.time() * 1e6)}"
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return self.url.rsplit("/", 1)[0] + f"/{name}"

    def stop(self) -> None:
        subprocess.run(self.as_user + [self.pg_ctl, "-D", str(self.data), "-m", "immediate", "stop"],
                       capture_output=True)
        shutil.rmtree(self.root, ignore_errors=True)
