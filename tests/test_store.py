"""The model store: discovery, verification, selection and safe reload."""

from __future__ import annotations

import json
import threading
import time

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from service.domain.errors import InvalidRequest
from service.model import torchscript
from service.store import ModelStore
from tests.conftest import tiny_request, wait_ready
from tests.factories import add_version

TOKEN = "s3cret"


def test_discovers_every_version_and_serves_the_newest(tmp_path):
    for v in (1, 3, 2):
        add_version(tmp_path, v)
    store = ModelStore(tmp_path)
    report = store.reload()
    assert report["loaded"] == ["nahaco/1", "nahaco/2", "nahaco/3"] and not report["refused"]
    assert store.default().ref.version == 3
    (listing,) = store.listing()
    assert [v["version"] for v in listing["versions"]] == [1, 2, 3]
    assert [v["default"] for v in listing["versions"]] == [False, False, True]


def test_non_numeric_and_zero_padded_versions_are_ignored(tmp_path, caplog):
    """Triton's rule: only positive integers without leading zeros are versions."""
    add_version(tmp_path, 1)
    for bad in ("latest", "02", "0"):
        (tmp_path / "nahaco" / bad).mkdir()
    store = ModelStore(tmp_path)
    report = store.reload()
    assert report["loaded"] == ["nahaco/1"]
    assert sorted(r["path"].rsplit("/", 1)[1] for r in report["refused"]) == ["0", "02", "latest"]
    assert "without leading zeros" in caplog.text


def test_checksum_mismatch_is_never_loaded(tmp_path, monkeypatch):
    """A model.pt that does not match its manifest never reaches torch.jit.load."""
    folder = add_version(tmp_path, 1)
    with (folder / "model.pt").open("ab") as f:
        f.write(b"tampered")
    loaded = []
    monkeypatch.setattr(torchscript, "load", lambda p: loaded.append(p))
    store = ModelStore(tmp_path)
    report = store.reload()
    assert loaded == [] and store.default() is None
    assert "checksum mismatch" in report["refused"][0]["reason"]


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda m: "{not json", "bad manifest"),
        (lambda m: json.dumps({k: v for k, v in m.items() if k != "sha256"}), "bad manifest"),
        (lambda m: json.dumps({**m, "version": 7}), "folder is nahaco/1"),
        (lambda m: json.dumps({**m, "features": {**m["features"], "version": 99}}), "feature spec version 99"),
    ],
)
def test_bad_manifest_is_refused(tmp_path, edit, reason):
    folder = add_version(tmp_path, 1)
    manifest = json.loads((folder / "manifest.json").read_text())
    (folder / "manifest.json").write_text(edit(manifest))
    store = ModelStore(tmp_path)
    report = store.reload()
    assert store.default() is None and reason in report["refused"][0]["reason"]


def test_missing_model_file_is_refused(tmp_path):
    folder = add_version(tmp_path, 1)
    (folder / "model.pt").unlink()
    assert "needs both" in ModelStore(tmp_path).reload()["refused"][0]["reason"]


def test_pinned_default_and_per_request_version(tmp_path):
    add_version(tmp_path, 1)
    add_version(tmp_path, 2)
    store = ModelStore(tmp_path, pinned=1)
    store.reload()
    assert store.default().ref.version == 1
    assert store.get(2).ref.version == 2
    with pytest.raises(InvalidRequest) as err:
        store.get(9)
    assert err.value.field == "solver.model_version"


def test_missing_store_is_expert_only(tmp_path):
    store = ModelStore(tmp_path / "absent")
    store.reload()
    assert store.default() is None and store.expert_only()
    assert "does not exist" in store.empty_reason()


def _client(tmp_path, **kw) -> TestClient:
    return TestClient(create_app(Settings(model_store=tmp_path, warmup=False, admin_token=TOKEN, **kw)))


def test_api_plans_name_the_model_version(tmp_path):
    """Each neural plan names model, version and sha256; a request may pick a version."""
    add_version(tmp_path, 1)
    add_version(tmp_path, 2, seed=1)
    with _client(tmp_path) as c:
        body = tiny_request(heuristic="neural")
        r = c.post("/v1/plans", json=body)
        assert r.status_code == 200, r.text
        assert r.json()["model"]["version"] == 2 and len(r.json()["model"]["sha256"]) == 64
        body["solver"]["model_version"] = 1
        assert c.post("/v1/plans", json=body).json()["model"]["version"] == 1
        listing = c.get("/v1/models").json()["models"][0]
        assert [v["version"] for v in listing["versions"]] == [1, 2]
        manifest = c.get("/v1/models/nahaco/1").json()
        assert manifest["metrics"]["val_gap_vs_expert"] == pytest.approx(-0.01)
        assert c.get("/v1/models/nahaco/5").status_code == 404
        metrics = c.get("/metrics").text
        assert 'nahaco_model_in_use{name="nahaco",purpose="route",version="2"} 1.0' in metrics
        assert 'nahaco_model_in_use{name="nahaco",purpose="fleet",version="2"} 1.0' in metrics  # no fleet model
        assert 'nahaco_model_plans_total{heuristic="neural",version="1"} 1.0' in metrics


def test_reload_adds_a_version_while_a_plan_is_in_flight(tmp_path):
    """In-flight plans finish on the model they started with; new plans get the new one."""
    add_version(tmp_path, 1)
    with _client(tmp_path) as c:
        body = tiny_request(heuristic="neural")
        body["solver"].pop("iterations")
        body["solver"].update(time_limit_ms=1500, stop_when_converged=False)
        result = {}
        t = threading.Thread(target=lambda: result.update(r=c.post("/v1/plans", json=body)))
        t.start()
        time.sleep(0.4)
        add_version(tmp_path, 2, seed=3)
        r = c.post("/v1/models/reload", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200 and r.json()["default"]["version"] == 2
        t.join()
        assert result["r"].status_code == 200 and result["r"].json()["model"]["version"] == 1
        fresh = tiny_request(heuristic="neural")
        assert c.post("/v1/plans", json=fresh).json()["model"]["version"] == 2


def test_reload_with_a_broken_file_keeps_the_old_version(tmp_path):
    folder = add_version(tmp_path, 1)
    with _client(tmp_path) as c:
        (folder / "model.pt").write_bytes(b"garbage")
        r = c.post("/v1/models/reload", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200
        assert r.json()["loaded"] == ["nahaco/1"] and "checksum" in r.json()["refused"][0]["reason"]
        assert c.post("/v1/plans", json=tiny_request(heuristic="neural")).json()["model"]["version"] == 1


def test_reload_needs_the_admin_token(tmp_path):
    with _client(tmp_path) as c:
        assert c.post("/v1/models/reload").status_code == 401
        assert c.post("/v1/models/reload", headers={"Authorization": "Bearer nope"}).status_code == 401
        for bare in (TOKEN, f"Basic {TOKEN}", f"Bearer{TOKEN}"):  # the token alone, or another scheme
            assert c.post("/v1/models/reload", headers={"Authorization": bare}).status_code == 401
        assert c.post("/v1/models/reload", headers={"Authorization": f"bearer {TOKEN}"}).status_code == 200
    with TestClient(create_app(Settings(model_store=tmp_path, warmup=False))) as c:
        r = c.post("/v1/models/reload", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 403 and r.json()["error"]["code"] == "forbidden"


def test_readiness_before_and_after_the_model_loads(tmp_path):
    """A store with versions but none loadable is not ready; after a good reload it is."""
    folder = add_version(tmp_path, 1)
    good = (folder / "model.pt").read_bytes()
    (folder / "model.pt").write_bytes(b"broken")
    with _client(tmp_path) as c:
        r = c.get("/readyz")
        assert r.status_code == 503 and r.json()["mode"] == "model-missing"
        (folder / "model.pt").write_bytes(good)
        c.post("/v1/models/reload", headers={"Authorization": f"Bearer {TOKEN}"})
        r = c.get("/readyz")
        assert r.status_code == 200 and r.json()["model"]["version"] == 1


def test_warmup_with_a_model_makes_the_service_ready(tmp_path):
    add_version(tmp_path, 1)
    with TestClient(create_app(Settings(model_store=tmp_path, warmup=True))) as c:
        body = wait_ready(c)
        assert body["status"] == "ready" and body["mode"] == "neural+expert"


@pytest.mark.parametrize("what", ["model.pt", "manifest.json"])
def test_a_link_out_of_the_store_is_refused(tmp_path, what):
    """A version whose file is a symbolic link to a file outside the store (a valid model
    even, with a matching checksum) is never loaded."""
    outside = add_version(tmp_path / "elsewhere", 1)
    folder = add_version(tmp_path / "store", 1)
    (folder / what).unlink()
    (folder / what).symlink_to(outside / what)
    report = ModelStore(tmp_path / "store").reload()
    assert report["loaded"] == [] and "resolves outside the store" in report["refused"][0]["reason"]


def test_the_checked_bytes_are_the_bytes_loaded(tmp_path, monkeypatch):
    """model.pt is read once: torch.jit.load gets the bytes whose sha256 was checked, not
    the file again (which could have been swapped in between)."""
    add_version(tmp_path, 1)
    sources = []
    load = torchscript.load
    monkeypatch.setattr(torchscript, "load", lambda source: sources.append(source) or load(source))
    ModelStore(tmp_path).reload()
    (source,) = sources
    assert not isinstance(source, (str, type(tmp_path))) and hasattr(source, "read")


def test_a_version_that_was_not_promoted_never_serves_by_default(tmp_path):
    """Newer, but validated worse than the default it was measured against: the older
    promoted version serves, and the listing says why; pinning it still serves it."""
    add_version(tmp_path, 1)
    folder = add_version(tmp_path, 2, seed=1)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["promotion"] = {"promoted": False, "forced": False, "val_gap_vs_expert": 0.045,
                             "baseline": {"version": 1, "val_gap_vs_expert": -0.01}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    store = ModelStore(tmp_path)
    store.reload()
    assert store.default().ref.version == 1
    (listing,) = store.listing()
    v1, v2 = listing["versions"]
    assert (v1["default"], v1["promoted"], v1["why"]) == (True, True, "the newest promoted route version")
    assert not v2["default"] and not v2["promoted"]
    assert v2["why"] == "not promoted: validated +4.50% vs expert against version 1's -1.00% on the same held-out set"
    pinned = ModelStore(tmp_path, pinned=2)
    pinned.reload()
    assert pinned.default().ref.version == 2 and pinned.why(pinned.default()) == "pinned by NAHACO_MODEL_VERSION=2"


def test_auto_plans_with_the_network_only_where_it_measured_better(tmp_path):
    """The default heuristic rule: the network for a single route without local search,
    Eq. 7 with local search on and for fleets; the response names the one used."""
    add_version(tmp_path, 1)
    with _client(tmp_path) as c:
        def used(**solver) -> tuple[str, dict | None]:
            body = tiny_request(**solver)
            if solver.pop("fleet", False):
                body["solver"].pop("fleet")
                body["agvs"] = [{"id": "agv1", "start": "a"}]
            r = c.post("/v1/plans", json=body)
            assert r.status_code == 200, r.text
            return r.json()["solver"]["heuristic"], r.json()["model"]

        heuristic, model = used(local_search=False)
        assert heuristic == "neural" and model["version"] == 1
        assert used() == ("expert", None)
        assert used(local_search=False, fleet=True) == ("expert", None)
        assert used(heuristic="expert", local_search=False) == ("expert", None)
        assert used(heuristic="neural")[0] == "neural"


def test_auto_without_a_model_plans_with_eq7_and_says_so(tmp_path):
    with _client(tmp_path / "empty") as c:
        r = c.post("/v1/plans", json=tiny_request(local_search=False))
        assert r.status_code == 200, r.text
        assert r.json()["solver"]["heuristic"] == "expert" and r.json()["model"] is None
        assert any("heuristic auto chose the network" in w for w in r.json()["solver"]["warnings"])
        assert c.post("/v1/plans", json=tiny_request(heuristic="neural")).status_code == 503
