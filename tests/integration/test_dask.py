"""The Dask executor: a real ``dask.distributed.LocalCluster`` on 127.0.0.1 gives the local numbers."""

from __future__ import annotations

import io
import socket
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from distributed import LocalCluster

from gcs.cli import main as gcs_main
from gcs.experiments.runner import dask_executor
from vehicles.core.config import ConfigError

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as c:
        yield c


def run(*argv: str) -> int:
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
        return gcs_main(["experiments", *argv])


def test_cluster_listens_on_loopback_only(cluster: LocalCluster) -> None:
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    for addr in cluster.scheduler_info["workers"]:
        assert addr.startswith("tcp://127.0.0.1:")


@pytest.mark.parametrize("name", ["fig9", "planners"])
def test_dask_gives_the_same_csv_as_local(cluster: LocalCluster, name: str, tmp_path: Path) -> None:
    common = ["--runs", "3", "--steps", "15", "--seed", "7"]
    assert run(name, *common, "--out", str(tmp_path / "local"), "--workers", "1") == 0
    assert (
        run(
            name,
            *common,
            "--out",
            str(tmp_path / "dask"),
            "--executor",
            "dask",
            "--scheduler",
            cluster.scheduler_address,
        )
        == 0
    )
    csvs = sorted(p.name for p in (tmp_path / "local").glob("*.csv"))
    assert csvs and csvs == sorted(p.name for p in (tmp_path / "dask").glob("*.csv"))
    for f in csvs:
        local = (tmp_path / "local" / f).read_bytes()
        assert local == (tmp_path / "dask" / f).read_bytes(), f
        assert local.count(b"\n") > 3


def test_unreachable_scheduler_is_a_clear_error() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match=f"127.0.0.1:{port}"):
        with dask_executor(f"tcp://127.0.0.1:{port}", timeout=1.0):
            pass
