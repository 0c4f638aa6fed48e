"""Every JSON answer of the API has a published contract: a pydantic model in the OpenAPI.

A 2xx answer's schema must be a model (a ``$ref`` to a component, or an object with
``properties``) or a list of models; a bare ``{"type": "object"}`` (a handler returning
``dict[str, Any]``) has no contract a client can read. The exceptions are files (images and
downloads), each listed with its reason; the pages (HTML) are not in the schema at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from app.main import create_app
from tests.api.conftest import make_settings

#: (method, path) -> why its 2xx answer is not a JSON model.
FILE_ANSWERS = {
    ("get", "/api/v1/poses/{pose_id}/images/{side}"): "a PNG image",
    ("get", "/api/v1/poses/{pose_id}/images/{side}/crop"): "a PNG image",
    ("get", "/api/v1/detections/{detection_id}/score-maps/{side}/image"): "a PNG image",
    ("get", "/api/v1/model-sets/{model_set_id}/files/models.zip"): "a zip of model files",
    ("get", "/api/v1/jobs/{job_id}/files/dataset.zip"): "a zip of a dataset folder",
    ("get", "/api/v1/jobs/{job_id}/files/{name}"): (
        "a file an export job wrote (CSV, or a JSON document the export format defines)"
    ),
}


@pytest.fixture(scope="module")
def openapi(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp: Path = tmp_path_factory.mktemp("openapi")
    document: dict[str, Any] = create_app(make_settings(tmp, run_jobs=False)).openapi()
    return document


def _is_model(schema: dict[str, Any]) -> bool:
    if "$ref" in schema or "properties" in schema:
        return True
    return schema.get("type") == "array" and _is_model(schema.get("items", {}))


def _answers(openapi: dict[str, Any]) -> list[tuple[str, str, str, dict[str, Any]]]:
    return [
        (method, path, code, answer)
        for path, operations in openapi["paths"].items()
        for method, operation in operations.items()
        for code, answer in operation["responses"].items()
        if code.startswith("2")
    ]


def test_every_json_answer_is_a_model(openapi: dict[str, Any]) -> None:
    untyped = []
    for method, path, code, answer in _answers(openapi):
        if (method, path) in FILE_ANSWERS:
            continue
        content = answer.get("content", {})
        if set(content) != {"application/json"}:
            untyped.append(f"{method.upper()} {path} {code}: content {sorted(content)}")
            continue
        schema = content["application/json"].get("schema", {})
        if not _is_model(schema):
            untyped.append(f"{method.upper()} {path} {code}: schema {schema}")
    assert untyped == []


def test_file_answers_declare_their_media_types(openapi: dict[str, Any]) -> None:
    declared = {}
    for method, path, _, answer in _answers(openapi):
        if (method, path) in FILE_ANSWERS:
            declared[(method, path)] = sorted(answer.get("content", {}))
    assert declared == {
        ("get", "/api/v1/poses/{pose_id}/images/{side}"): ["image/png"],
        ("get", "/api/v1/poses/{pose_id}/images/{side}/crop"): ["image/png"],
        ("get", "/api/v1/detections/{detection_id}/score-maps/{side}/image"): ["image/png"],
        ("get", "/api/v1/model-sets/{model_set_id}/files/models.zip"): ["application/zip"],
        ("get", "/api/v1/jobs/{job_id}/files/dataset.zip"): ["application/zip"],
        ("get", "/api/v1/jobs/{job_id}/files/{name}"): ["application/json", "text/csv"],
    }


def test_pages_are_not_in_the_schema(openapi: dict[str, Any]) -> None:
    assert [path for path in openapi["paths"] if not path.startswith("/api/v1/")] == []


def test_analysis_answers_publish_their_fields(openapi: dict[str, Any]) -> None:
    components = openapi["components"]["schemas"]
    ok = openapi["paths"]["/api/v1/summary"]["get"]["responses"]["200"]
    ref = ok["content"]["application/json"]["schema"]["$ref"]
    summary = components[ref.rsplit("/", 1)[-1]]
    assert sorted(summary["properties"]) == ["datasets", "model_sets", "pairs", "rigs"]
    assert summary["additionalProperties"] is False


QUEUE_FILTERS = [
    "dataset_id",
    "model_set_id",
    "pose_id",
    "rig_id",
    "data_set",
    "resolution",
    "sol_min",
    "sol_max",
    "residual_min_mm",
    "residual_max_mm",
    "metric",
    "queue",
    "mine_unreviewed",
]


def test_queue_query_parameters_come_from_its_models(openapi: dict[str, Any]) -> None:
    def names(path: str) -> list[str]:
        return [p["name"] for p in openapi["paths"][path]["get"]["parameters"]]

    assert sorted(names("/api/v1/detections")) == sorted(
        [*QUEUE_FILTERS, "cursor", "offset", "limit"]
    )
    assert sorted(names("/api/v1/detections/position")) == sorted([*QUEUE_FILTERS, "detection_id"])
    metric = next(
        p
        for p in openapi["paths"]["/api/v1/detections"]["get"]["parameters"]
        if p["name"] == "metric"
    )
    assert metric["schema"]["anyOf"][0] == {"items": {"type": "string"}, "type": "array"}
