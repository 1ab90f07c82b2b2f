"""The model store: discovery, manifests, checksums, loading and safe reload.

Layout (Triton's rules for versions): ``<root>/<name>/<version>/{model.pt,
manifest.json}``, where a version folder is a positive integer without leading
zeros; anything else is skipped with a warning. A TorchScript file is code, so its
sha256 is checked against the manifest before ``torch.jit.load`` reads it, on the very
bytes it then loads (read once: a file swapped between the check and the load changes
nothing), and only files inside the store are read (a link out of it is refused).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from service.domain.errors import InvalidRequest, ModelUnavailable
from service.domain.problem import Problem
from service.domain.schemas import ModelRef
from service.model import features as feats
from service.model import lean, torchscript

log = logging.getLogger("service.store")


class FeatureSpec(BaseModel):
    model_config = ConfigDict(extra="allow")
    kind: Literal["route", "fleet"] = Field("route", description="What the model was trained for: single routes "
                                            "(absent: route) or fleet plans, whose features add the fleet's inputs")
    version: int
    k: int = Field(ge=2)


class PromotionBaseline(BaseModel):
    version: int | None = Field(description="The default version it was measured against; null: there was none")
    val_gap_vs_expert: float | None


class Promotion(BaseModel):
    """Whether a version may serve by default, and the measurement that decided it: its
    validation gap against the default's, on the same held-out set (or --promote)."""

    model_config = ConfigDict(extra="allow")
    promoted: bool
    forced: bool = False
    val_gap_vs_expert: float | None = None
    baseline: PromotionBaseline | None = None


class Manifest(BaseModel):
    """manifest.json of one model version."""

    model_config = ConfigDict(extra="allow", protected_namespaces=())
    name: str
    version: int = Field(ge=1)
    created: str
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    features: FeatureSpec
    training: dict = Field(default_factory=dict)
    metrics: dict = Field(default_factory=dict)
    promotion: Promotion | None = Field(None, description="Absent (versions made before promotion existed): "
                                        "promoted")

    @property
    def promoted(self) -> bool:
        return self.promotion is None or self.promotion.promoted


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class LoadedModel:
    """A verified, loaded model version; immutable, so in-flight plans keep theirs."""

    ref: ModelRef
    manifest: Manifest
    module: torch.jit.ScriptModule
    forward: lean.Forward  # the module's forward on numpy features, through ``runtime``
    runtime: str  # "lean" (service.model.lean, checked against the module) or "torchscript"

    @property
    def beta(self) -> float:
        """Exponent of this heuristic in Eq. 2: the one it was trained with."""
        return float(self.manifest.training.get("colony_beta", 1.0))

    @property
    def purpose(self) -> str:
        """route or fleet: the plans it was trained for (its features' kind)."""
        return self.manifest.features.kind

    def heuristic(self, problem: Problem, capacity: np.ndarray | None = None) -> np.ndarray:
        """(n, n) heuristic over the stops: the network's value per candidate leg, ~0
        elsewhere. A fleet model reads the whole fleet problem and the AGVs' (K, 3)
        ``capacity``; a route model reads the stops alone and ignores it."""
        k = self.manifest.features.k
        stops = problem.stops()
        if self.purpose == "fleet":
            if capacity is None:
                raise ValueError("a fleet model needs the AGVs' capacities")
            f = feats.build_fleet(problem, capacity, k)
        else:
            f = feats.build(stops, k)
        out = self.forward(f.nodes, f.edge_index, f.edges, f.dynamic)
        return feats.to_matrix(stops.cost, f.edge_index, out.astype(np.float64))


def scripted_forward(module: torch.jit.ScriptModule) -> lean.Forward:
    def forward(nodes: np.ndarray, edge_index: np.ndarray, edges: np.ndarray, dynamic: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return module(torch.from_numpy(nodes), torch.from_numpy(edge_index), torch.from_numpy(edges),
                          torch.from_numpy(dynamic)).numpy()
    return forward


def serving_forward(module: torch.jit.ScriptModule, k: int, label: str) -> tuple[lean.Forward, str]:
    """The lean runtime of a module's weights where it computes what the module does (on
    :func:`service.model.lean.probe` inputs, within ``lean.AGREEMENT``), else the module
    itself: a network the lean runtime does not know is served as TorchScript, slower."""
    scripted = scripted_forward(module)
    try:
        net = lean.LeanNet({key: t.numpy() for key, t in module.state_dict().items()})
        gap = lean.disagreement(net, scripted, k)
    except lean.UNKNOWN_NETWORK as exc:
        log.warning("model %s: serving TorchScript, the lean runtime cannot run it (%s)", label,
                    str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        return scripted, "torchscript"
    if not gap <= lean.AGREEMENT:
        log.warning("model %s: serving TorchScript, the lean runtime differs by %.2g on the probe", label, gap)
        return scripted, "torchscript"
    return net, "lean"


class RefusedModel(BaseModel):
    path: str
    reason: str


def _inside(root: Path, path: Path) -> None:
    """Refuse a path that resolves outside the store (a symbolic link out of it)."""
    if not path.resolve().is_relative_to(root.resolve()):
        raise ValueError(f"{path.name} resolves outside the store ({path.resolve()})")


def _load_version(root: Path, folder: Path, name: str, version: int) -> LoadedModel:
    """Validate and load one version folder; raises ValueError saying why not."""
    manifest_path, model_path = folder / "manifest.json", folder / "model.pt"
    if not manifest_path.is_file() or not model_path.is_file():
        raise ValueError("needs both manifest.json and model.pt")
    _inside(root, manifest_path)
    _inside(root, model_path)
    try:
        manifest = Manifest.model_validate(json.loads(manifest_path.read_text()))
    except (json.JSONDecodeError, ValidationError) as exc:
        raise ValueError(f"bad manifest: {exc}".splitlines()[0]) from exc
    if (manifest.name, manifest.version) != (name, version):
        raise ValueError(f"manifest says {manifest.name}/{manifest.version}, folder is {name}/{version}")
    if manifest.features.version != feats.KINDS[manifest.features.kind]:
        raise ValueError(f"{manifest.features.kind} feature spec version {manifest.features.version}, this service "
                         f"builds {feats.KINDS[manifest.features.kind]}")
    data = model_path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if digest != manifest.sha256:
        raise ValueError(f"checksum mismatch: model.pt is {digest[:12]}..., manifest says {manifest.sha256[:12]}...")
    try:
        module = torchscript.load(io.BytesIO(data))
    except Exception as exc:  # a corrupt file: torch raises many kinds
        raise ValueError(f"torch.jit.load failed: {exc}".splitlines()[0]) from exc
    forward, runtime = serving_forward(module, manifest.features.k, f"{name}/{version}")
    return LoadedModel(ModelRef(name=name, version=version, sha256=digest), manifest, module, forward, runtime)


def _version_folders(root: Path) -> tuple[list[tuple[str, int, Path]], list[RefusedModel]]:
    found, skipped = [], []
    if not root.is_dir():
        return found, skipped
    for model_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for vdir in sorted(p for p in model_dir.iterdir() if p.is_dir()):
            if not vdir.name.isdigit() or vdir.name.startswith("0"):
                log.warning("ignoring %s: version folders are positive integers without leading zeros", vdir)
                skipped.append(RefusedModel(path=str(vdir), reason="not a numeric version"))
                continue
            found.append((model_dir.name, int(vdir.name), vdir))
    return found, skipped


class ModelStore:
    """Every valid version under ``root``; serves ``name`` at ``pinned`` or its newest."""

    def __init__(self, root: Path, name: str = "nahaco", pinned: int | None = None):
        self.root = Path(root)
        self.name = name
        self.pinned = pinned
        self._models: dict[tuple[str, int], LoadedModel] = {}
        self._refused: list[RefusedModel] = []
        self._has_versions = False  # any version folder of `name` at the last scan
        self._lock = threading.Lock()

    def reload(self) -> dict:
        """Rescan the store. New versions appear; a version that fails to load keeps
        its previously loaded copy serving. Returns what was loaded and refused."""
        with self._lock:
            found, refused = _version_folders(self.root)
            models: dict[tuple[str, int], LoadedModel] = {}
            for name, version, folder in found:
                old = self._models.get((name, version))
                try:
                    _inside(self.root, folder / "model.pt")
                    if old is not None and sha256_of(folder / "model.pt") == old.ref.sha256:
                        models[(name, version)] = old  # unchanged: keep the loaded module
                        continue
                    models[(name, version)] = _load_version(self.root, folder, name, version)
                    log.info("loaded model %s/%d (runtime %s)", name, version, models[(name, version)].runtime)
                except (ValueError, OSError) as exc:
                    log.error("refusing model %s/%d: %s", name, version, exc)
                    refused.append(RefusedModel(path=str(folder), reason=str(exc)))
                    if old is not None:
                        models[(name, version)] = old
            self._models = models
            self._refused = refused
            self._has_versions = any(name == self.name for name, _, _ in found)
            if self.default() is None:
                log.warning("no servable model %r in %s: planning expert-only (%s)",
                            self.name, self.root, self.empty_reason())
            return {
                "loaded": [f"{n}/{v}" for n, v in sorted(models)],
                "refused": [r.model_dump() for r in refused],
                "default": self.default().ref.model_dump() if self.default() else None,
            }

    def default(self, exclude: int | None = None, purpose: str = "route") -> LoadedModel | None:
        """The model that plans ``purpose`` (route or fleet) by default: the pinned version
        where it is of that purpose, else the newest promoted one of it (other than
        ``exclude``): a version that validated worse than the default it was measured
        against never becomes it by being newer. Fleets without a fleet model of their own
        plan with the route default, as they did before fleet models existed."""
        models = self.models_of_name()
        if self.pinned is not None:
            pinned = models.get(self.pinned)
            if pinned is None or pinned.purpose == purpose:
                return pinned
        versions = [v for v, m in models.items() if m.purpose == purpose and m.manifest.promoted and v != exclude]
        if versions:
            return models[max(versions)]
        return self.default(exclude, "route") if purpose == "fleet" else None

    def models_of_name(self) -> dict[int, LoadedModel]:
        return {v: m for (n, v), m in self._models.items() if n == self.name}

    def why(self, model: LoadedModel) -> str:
        """Why a version is, or is not, the default of its purpose (GET /v1/models)."""
        default, p = self.default(purpose=model.purpose), model.manifest.promotion
        if model is default:
            return (f"pinned by NAHACO_MODEL_VERSION={self.pinned}" if self.pinned is not None
                    and model.ref.version == self.pinned else f"the newest promoted {model.purpose} version")
        if model.manifest.promoted:
            return (f"promoted, but not the newest promoted {model.purpose} version" if self.pinned is None
                    else "not the pinned version")
        base = p.baseline if p is not None else None
        if p is not None and p.val_gap_vs_expert is not None and base is not None and base.val_gap_vs_expert is not None:
            return (f"not promoted: validated {p.val_gap_vs_expert:+.2%} vs expert against version {base.version}'s "
                    f"{base.val_gap_vs_expert:+.2%} on the same held-out set")
        return "not promoted"

    def get(self, version: int | None, purpose: str = "route") -> LoadedModel:
        """The model a request of ``purpose`` (route or fleet) plans with (``version``
        None: that purpose's default). A fleet model cannot plan a single route: its
        features are the fleet's."""
        if version is None:
            model = self.default(purpose=purpose)
            if model is None:
                raise ModelUnavailable(
                    "no_model", f"no model is loaded ({self.empty_reason()}): use heuristic 'expert'",
                    "solver.heuristic",
                )
            return model
        model = self._models.get((self.name, version))
        if model is None:
            have = sorted(v for n, v in self._models if n == self.name)
            raise InvalidRequest(
                "unknown_model_version", f"model {self.name!r} has no version {version} (has {have})",
                "solver.model_version",
            )
        if model.purpose == "fleet" and purpose != "fleet":
            raise InvalidRequest(
                "model_purpose", f"model {self.name}/{version} was trained for fleet plans and reads the AGVs: "
                "a request without agvs plans with a route model", "solver.model_version",
            )
        return model

    def expert_only(self) -> bool:
        """True when the store holds no version of the served model at all (nor a pin):
        the service then plans with the expert heuristic and says so. A store whose
        versions all failed to load is a fault, not expert-only mode."""
        return self.pinned is None and not self._has_versions

    def empty_reason(self) -> str:
        if not self.root.is_dir():
            return f"store {self.root} does not exist"
        if self.pinned is not None and (self.name, self.pinned) not in self._models:
            return f"pinned version {self.name}/{self.pinned} is not loaded"
        if not any(n == self.name for n, _ in self._models):
            return f"no valid version of {self.name!r} in {self.root}"
        return ""

    def listing(self) -> list[dict]:
        """Each model with its versions, which one is default, and what was refused."""
        models = dict(self._models)
        defaults = {p: self.default(purpose=p) for p in feats.KINDS}
        names = sorted({n for n, _ in models} | {self.name})
        out = []
        for name in names:
            versions = [
                {"version": v, "state": "loaded", "sha256": m.ref.sha256, "created": m.manifest.created,
                 "purpose": m.purpose, "default": defaults["route"] is m,
                 "default_for": [p for p, d in defaults.items() if d is m], "promoted": m.manifest.promoted,
                 "why": self.why(m), "runtime": m.runtime}
                for (n, v), m in sorted(models.items()) if n == name
            ]
            refused = [r.model_dump() for r in self._refused if Path(r.path).parent.name == name]
            out.append({"name": name, "versions": versions, "refused": refused})
        return out

    def manifest(self, name: str, version: int) -> Manifest | None:
        model = self._models.get((name, version))
        return model.manifest if model is not None else None
