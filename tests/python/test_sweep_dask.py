"""The cluster backend of `quell sweep`: scripts/sweep_dask.py on a local Dask cluster of two
worker processes gives the files of the local backend byte for byte, retries a failed shard and
keeps shard files already written."""
import importlib.util
import subprocess

import pytest
from dask.distributed import Client, LocalCluster

from conftest import FMU_DIR, HARNESS, ROOT

SPEC = ROOT / "tests" / "scenarios" / "sweep_short.toml"
FILES = ["samples.csv", "summary.json", "summary.md"]


def driver():
    spec = importlib.util.spec_from_file_location("sweep_dask", ROOT / "scripts" / "sweep_dask.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def client():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "out"
    subprocess.run([HARNESS, "--quiet", "sweep", SPEC, "--fmus", FMU_DIR, "--out", out],
                   check=True)
    return {name: (out / name).read_bytes() for name in FILES}


def test_two_dask_workers_give_the_local_files_byte_for_byte(client, local, tmp_path):
    code, shards = driver().sweep(SPEC, tmp_path, client, shards=5, quiet=True)
    assert code == 0
    assert [s[1] for s in shards] == [0, 1, 2, 3, 4]
    assert all(s[0] == "ran" for s in shards)
    # Both worker processes took part.
    assert len({s[3] for s in shards}) == 2
    for name in FILES:
        assert (tmp_path / name).read_bytes() == local[name], name
    assert local["samples.csv"].count(b"\n") == 25


def test_a_failed_shard_is_retried_and_written_shards_are_kept(client, local, tmp_path):
    # Shard 0 of 4 ran earlier (an interrupted run); shard 1's first attempt fails.
    subprocess.run([HARNESS, "--quiet", "sweep", SPEC, "--fmus", FMU_DIR, "--out", tmp_path,
                    "--shard", "0/4"], check=True)
    marker = tmp_path / "fail-once"
    marker.write_text("")
    code, shards = driver().sweep(SPEC, tmp_path, client, shards=4, fail_once=str(marker),
                                  quiet=True)
    assert code == 0
    assert not marker.exists()
    assert [s[0] for s in shards] == ["kept", "ran", "ran", "ran"]
    for name in FILES:
        assert (tmp_path / name).read_bytes() == local[name], name


def test_shards_of_another_split_are_refused(client, tmp_path):
    subprocess.run([HARNESS, "--quiet", "sweep", SPEC, "--fmus", FMU_DIR, "--out", tmp_path,
                    "--shard", "0/3"], check=True)
    with pytest.raises(SystemExit, match="another split"):
        driver().sweep(SPEC, tmp_path, client, shards=4, quiet=True)
