"""Sweeps under hostile-but-realistic use (cases numbered as in the hardening issue):
8 Dask on loopback; 13 the sweep's problem copy."""

from __future__ import annotations

import urllib.error
import urllib.request
from pathlib import Path

import pytest
from cli_cases import LTI


def _http_status(url: str) -> int:
    try:
        return urllib.request.urlopen(url, timeout=20).status
    except urllib.error.HTTPError as exc:
        return exc.code


@pytest.mark.parametrize("dashboard, served", [(None, False), (True, True)])
def test_case08_local_dask_cluster_listens_on_loopback_only(dashboard, served):
    pytest.importorskip("distributed")
    from ilc_opt.sweep import local_client

    with local_client(1, dashboard=dashboard) as client:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert all(w.startswith("tcp://127.0.0.1:") for w in client.scheduler_info()["workers"])
        socks = [s.getsockname()[:2] for s in
                 client.cluster.scheduler.http_server._sockets.values()]
        assert socks and all(host == "127.0.0.1" for host, _ in socks)
        code = _http_status(f"http://127.0.0.1:{socks[0][1]}/status")
        assert (code == 200) == served


def test_case13_the_sweeps_problem_copy_is_checked_before_use(tmp_path):
    from ilc_opt.sweep.run import _local_problem_file

    source = Path(LTI).read_text()
    copy = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert copy.read_text() == source
    assert not copy.parent.parent.stat().st_mode & 0o077  # private to this user
    copy.write_text("raise SystemExit('tampered')\n")
    again = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert again == copy and again.read_text() == source
