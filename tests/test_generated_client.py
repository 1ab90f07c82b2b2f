"""A client generated from openapi/openapi.json (openapi-python-client) reads our errors."""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import tiny_request
from tests.servers import ServerProcess

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_generated_client_reads_a_422s_field(tmp_path, monkeypatch):
    exe = shutil.which("openapi-python-client")
    if exe is None:
        pytest.fail("openapi-python-client is missing: install the dev extra (pip install -e '.[dev]')")
    subprocess.run([exe, "generate", "--path", str(ROOT / "openapi" / "openapi.json"), "--output-path",
                    str(tmp_path / "client"), "--meta", "none"], check=True, capture_output=True)
    monkeypatch.syspath_prepend(str(tmp_path))
    client_pkg = importlib.import_module("client")
    plans = importlib.import_module("client.api.plans.plans_create_plan")
    models = importlib.import_module("client.models")

    server = ServerProcess({"NAHACO_WARMUP": "false", "NAHACO_MODEL_STORE": str(tmp_path / "store")})
    try:
        api = client_pkg.Client(base_url=server.base, raise_on_unexpected_status=True)
        bad = tiny_request()
        bad["cargo"][2]["node"] = "nowhere"
        r = plans.sync_detailed(client=api, body=models.PlanRequest.from_dict(bad))
        assert r.status_code == 422
        assert isinstance(r.parsed, models.ErrorResponse)
        assert (r.parsed.error.code, r.parsed.error.field) == ("unknown_node", "cargo[2].node")
        ok = plans.sync_detailed(client=api, body=models.PlanRequest.from_dict(tiny_request()))
        assert ok.status_code == 200 and ok.parsed.totals.cost > 0
    finally:
        server.close()
    assert sys.modules.get("client") is client_pkg
