"""An external Dask cluster for the tests: ``dask scheduler`` and ``dask worker`` processes, each
started in a working directory of its own (its cwd and TMPDIR there), on 127.0.0.1.

Nothing is shared with the test process but the environment given (the S3 server's endpoint and
test credentials, tests.s3server.environ_with): a worker on a bucket data root sees the data only
through the object store, as on a cluster whose machines share no file system.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

START_TIMEOUT_S = 60
STOP_TIMEOUT_S = 20
DASK = str(Path(sys.executable).with_name("dask"))  # the venv's console script


@dataclass(frozen=True)
class ExternalCluster:
    """A running scheduler's address and the working directory of each process."""

    address: str
    scheduler_dir: Path
    worker_dirs: tuple[Path, ...]


def _own_dir(base: Path, name: str, env: dict[str, str]) -> tuple[Path, dict[str, str]]:
    """An empty working directory ``base/name`` with its own tmp/, and ``env`` with TMPDIR
    pointing there (dask's local directory and every temporary folder of the process)."""
    cwd = base / name
    (cwd / "tmp").mkdir(parents=True)
    return cwd, {**env, "TMPDIR": str(cwd / "tmp"), "PYTHONUNBUFFERED": "1"}


def _wait_for_file(path: Path, proc: subprocess.Popen[bytes], what: str) -> dict[str, object]:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        with suppress(FileNotFoundError, json.JSONDecodeError):
            doc: dict[str, object] = json.loads(path.read_text())
            if doc.get("address"):
                return doc
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not start (see {path.parent}/log.txt)")
        time.sleep(0.1)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM each (a worker's nanny stops its worker), then SIGKILL what is left."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextmanager
def external_cluster(
    base: Path, env: dict[str, str], workers: int = 2
) -> Iterator[ExternalCluster]:
    """Run a scheduler and ``workers`` single-threaded workers (each with a nanny that restarts
    it), every process in its own empty folder under ``base``, for the block; ``env`` is each
    process's whole environment (its TMPDIR set to its own folder)."""
    from distributed import Client

    procs: list[subprocess.Popen[bytes]] = []
    try:
        sdir, senv = _own_dir(base, "scheduler", env)
        file = sdir / "scheduler.json"
        with (sdir / "log.txt").open("wb") as log:
            procs.append(
                subprocess.Popen(
                    [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(file)],
                    cwd=sdir, env=senv, stdout=log, stderr=subprocess.STDOUT,
                )
            )  # fmt: skip
        address = str(_wait_for_file(file, procs[0], "dask scheduler")["address"])
        dirs = []
        for i in range(workers):
            wdir, wenv = _own_dir(base, f"worker-{i}", env)
            dirs.append(wdir)
            with (wdir / "log.txt").open("wb") as log:
                procs.append(
                    subprocess.Popen(
                        [DASK, "worker", address, "--host", "127.0.0.1", "--name", f"w{i}",
                         "--nthreads", "1", "--no-dashboard",
                         "--local-directory", str(wdir / "tmp")],
                        cwd=wdir, env=wenv, stdout=log, stderr=subprocess.STDOUT,
                    )
                )  # fmt: skip
        with Client(address, timeout=f"{START_TIMEOUT_S}s") as client:  # type: ignore[no-untyped-call]
            client.wait_for_workers(workers, timeout=START_TIMEOUT_S)
        yield ExternalCluster(address, sdir, tuple(dirs))
    finally:
        _stop(procs[1:])  # workers first: a scheduler gone first leaves them retrying
        _stop(procs[:1])


def clean_environ() -> dict[str, str]:
    """os.environ without what would point a worker at this checkout's data (SITCOST_DATA) or
    at the test process's temporary folder."""
    drop = ("SITCOST_DATA", "TMPDIR", "TEMP", "TMP")
    return {k: v for k, v in os.environ.items() if k not in drop}
