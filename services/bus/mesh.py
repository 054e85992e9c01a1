"""Router meshes on one machine (tests, benchmarks, ``skytether up --routers N``).

Every router connects to every other one, so losing a router never cuts the others apart.
Zenoh's link-state routing (``routing/router/linkstate/transport_weights``) picks the paths: in
a *line* the links between neighbours weigh 1 and the others ``STANDBY_WEIGHT``, so traffic
follows the line while every router is up and takes a standby link when a router in between
dies; a *full* mesh weighs every link the same.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

STANDBY_WEIGHT = 1000
"""Weight of a link held in reserve (a neighbour's link weighs 1)."""


@dataclass(frozen=True)
class RouterSpec:
    name: str
    endpoint: str
    peers: tuple[str, ...]
    weights: tuple[tuple[str, int], ...] = ()

    @property
    def zid(self) -> str:
        return router_zid(self.name)


def router_zid(name: str) -> str:
    """A stable Zenoh id for a named router (weights name their link's far end by id)."""
    digest = hashlib.blake2b(name.encode(), digest_size=8).hexdigest()
    return "1" + digest[1:]  # no leading zero: Zenoh prints ids without one


def mesh(endpoints: list[str], layout: Literal["line", "full"] = "line") -> list[RouterSpec]:
    """Routers ``r0 … rN-1`` on ``endpoints``, each connected to all others."""
    names = [f"r{i}" for i in range(len(endpoints))]
    specs = []
    for i, (name, ep) in enumerate(zip(names, endpoints, strict=True)):
        peers = tuple(e for j, e in enumerate(endpoints) if j != i)
        weights: tuple[tuple[str, int], ...] = ()
        if layout == "line":
            weights = tuple(
                (router_zid(names[j]), 1 if abs(i - j) == 1 else STANDBY_WEIGHT)
                for j in range(len(endpoints))
                if j != i
            )
        specs.append(RouterSpec(name, ep, peers, weights))
    return specs


def config_doc(spec: RouterSpec) -> dict[str, Any]:
    """The part of a router's Zenoh config that a mesh adds (id and link weights)."""
    doc: dict[str, Any] = {"id": spec.zid}
    if spec.weights:
        doc["routing"] = {"router": {"linkstate": {"transport_weights": [
            {"dst_zid": zid, "weight": w} for zid, w in spec.weights
        ]}}}
    return doc


def write_config(spec: RouterSpec, folder: Path, base: dict[str, Any] | None = None) -> Path:
    """``folder/NAME.json5``: ``base`` (e.g. users and ACL) plus the mesh part."""
    folder.mkdir(parents=True, exist_ok=True)
    doc = dict(base or {})
    doc.update(config_doc(spec))
    path = folder / f"{spec.name}.json5"
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def nearest_first(specs: list[RouterSpec], home: int) -> list[str]:
    """Client endpoints for a service at router ``home``: it first, then by distance along the
    line (the fall-backs)."""
    order = sorted(range(len(specs)), key=lambda j: (abs(j - home), j))
    return [specs[j].endpoint for j in order]
