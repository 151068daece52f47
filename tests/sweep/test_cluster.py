"""The local Dask cluster of sweeps listens on loopback only (case 8 of the hardening
issue: Dask on loopback, the dashboard off unless asked for)."""

from __future__ import annotations

import urllib.error
import urllib.request

import pytest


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
