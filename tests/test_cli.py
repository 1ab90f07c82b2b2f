"""`python -m service plan FILE` prints the same response the HTTP path gives."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from tests.conftest import tiny_request
from tests.recompute import check_plan


def test_plan_command_prints_a_valid_plan(tmp_path):
    path = tmp_path / "req.json"
    body = tiny_request()
    path.write_text(json.dumps(body))
    out = subprocess.run([sys.executable, "-m", "service", "plan", str(path)], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "NAHACO_MODEL_STORE": str(tmp_path / "none")})
    assert out.returncode == 0, out.stderr
    check_plan(body, json.loads(out.stdout))


def test_plan_command_reports_bad_input(tmp_path):
    path = tmp_path / "req.json"
    body = tiny_request()
    body["depot"] = "nowhere"
    path.write_text(json.dumps(body))
    out = subprocess.run([sys.executable, "-m", "service", "plan", str(path)], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2 and json.loads(out.stderr.strip().splitlines()[-1])["error"]["field"] == "depot"


def test_compile_command_fills_numba_cache(tmp_path):
    """What the image runs when it is built: every warm-up plan, so that the kernels are on
    disk (an index per cached module) before the first start. On a cache the suite has
    already filled the index was there before; an empty cache would make this test the
    suite's whole compile (minutes), so the image check (../shared/tools/image-check) is
    what shows a fresh image ready without compiling."""
    out = subprocess.run([sys.executable, "-m", "service", "compile"], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "NAHACO_MODEL_STORE": str(tmp_path / "none")})
    assert out.returncode == 0, out.stderr
    assert "kernels compiled in" in out.stderr
    cache = os.environ.get("NUMBA_CACHE_DIR")
    import service.aco.fleet as fleet

    where = cache or os.path.join(os.path.dirname(fleet.__file__), "__pycache__")
    assert any(name.endswith(".nbi") for _, _, names in os.walk(where) for name in names)
