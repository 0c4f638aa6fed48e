"""Camera model sets in the database: stored by content, versioned by name.

Ingest, HIPS refits and diagnoses all make model sets; they go through
:func:`store_model_set`, so the same models under the same name are stored once, and new models
under a known name become its next version.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.models import CameraModel, CameraModelSet, DatasetModelSet
from kvres_core.camera import CameraModel as CoreCameraModel
from kvres_core.camera import format_model, parse_model
from kvres_core.io.dataset import ModelSet

__all__ = [
    "content_digest",
    "core_model_set",
    "link_model_set",
    "made_model_entries",
    "model_entry",
    "model_set_from_texts",
    "model_texts",
    "store_model_set",
]

ModelTexts = dict[str, dict[str, str]]


def model_entry(
    model: CoreCameraModel | str, *, resolution: str, camera: str, derived: bool, source: str
) -> dict[str, Any]:
    """One model of :func:`store_model_set`'s ``models``: a model, or its JPL text as made
    elsewhere (a job's worker), with where it came from."""
    text = model if isinstance(model, str) else format_model(model)
    kind = type(parse_model(text) if isinstance(model, str) else model).__name__
    return {
        "resolution": resolution,
        "camera": camera,
        "model_type": kind,
        "model_text": text,
        "derived": derived,
        "source": source,
    }


def made_model_entries(
    texts: Mapping[str, Mapping[str, str]], *, source: str
) -> list[dict[str, Any]]:
    """The entries of a set a job made (a refit, a diagnosis) from its texts by resolution and
    camera: full resolution as made, half resolution derived from it."""
    return [
        model_entry(text, resolution=res, camera=cam, derived=res == "half", source=source)
        for res, pair in sorted(texts.items())
        for cam, text in pair.items()
    ]


def model_texts(model_set: CameraModelSet) -> ModelTexts:
    """The set's JPL texts by resolution and camera, ``{"full": {"left", "right"}, "half": ...}``.

    ``"half"`` is there only when both half-resolution models are explicit (stored, not
    derived by scaling): as in a dataset folder's ``cameras/SET/half/`` (spec, "A dataset is a
    folder"), a derived half model is made again from the full one, never read.
    """
    texts: ModelTexts = {"full": {}, "half": {}}
    for m in model_set.models:
        if m.resolution == "full" or not m.derived:
            texts.setdefault(m.resolution, {})[m.camera] = m.model_text
    if set(texts["half"]) != {"left", "right"}:
        texts["half"] = {}
    return texts


def model_set_from_texts(name: str, texts: Mapping[str, Mapping[str, str]]) -> ModelSet:
    """The :class:`~kvres_core.io.dataset.ModelSet` of :func:`model_texts` (explicit half
    models kept, else derived)."""
    full, half = texts["full"], texts.get("half") or {}
    left = parse_model(full["left"], where=f"model set {name!r} left model")
    right = parse_model(full["right"], where=f"model set {name!r} right model")
    if "left" in half and "right" in half:
        half_left = parse_model(half["left"], where=f"model set {name!r} half left model")
        half_right = parse_model(half["right"], where=f"model set {name!r} half right model")
        return ModelSet(name, left, right, half_left, half_right)
    return ModelSet(name, left, right)


def core_model_set(model_set: CameraModelSet) -> ModelSet:
    """The stored set as a :class:`kvres_core.io.dataset.ModelSet` (explicit half models kept)."""
    return model_set_from_texts(model_set.name, model_texts(model_set))


def content_digest(document: Any) -> str:
    """SHA-256 of a JSON document in canonical form (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def store_model_set(
    *,
    session: Session,
    rig_id: int,
    name: str,
    models: Sequence[Mapping[str, Any]],
    provenance: str,
) -> CameraModelSet:
    """Find the model set of this rig and name with these models, or store it as a new version.

    ``models`` holds one mapping per stored model with the :class:`~app.models.CameraModel`
    fields ``resolution``, ``camera``, ``model_type``, ``model_text``, ``derived``, ``source``.
    """
    digest = content_digest(sorted((m["resolution"], m["camera"], m["model_text"]) for m in models))
    found = session.scalar(
        select(CameraModelSet).where(
            CameraModelSet.rig_id == rig_id,
            CameraModelSet.name == name,
            CameraModelSet.digest == digest,
        )
    )
    if found is not None:
        return found
    latest = session.scalar(
        select(func.max(CameraModelSet.version)).where(
            CameraModelSet.rig_id == rig_id, CameraModelSet.name == name
        )
    )
    found = CameraModelSet(
        rig_id=rig_id,
        name=name,
        version=(latest or 0) + 1,
        digest=digest,
        provenance=provenance,
        models=[CameraModel(**dict(m)) for m in models],
    )
    session.add(found)
    session.flush()
    return found


def link_model_set(*, session: Session, dataset_id: int, model_set_id: int) -> None:
    """Make a model set one of a dataset's (idempotent)."""
    upsert(
        session,
        DatasetModelSet,
        [{"dataset_id": dataset_id, "model_set_id": model_set_id}],
        keys=("dataset_id", "model_set_id"),
    )
