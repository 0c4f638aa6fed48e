from __future__ import annotations

from fastapi.testclient import TestClient


def test_health_answers_ok(client: TestClient) -> None:
    response = client.get("/api/v1/health")
    assert response.status_code == 200
    body = response.json()
    assert body["status"] == "ok"
    assert body["database"] == "ok"
    assert body["job_runner"] is True


def test_openapi_lists_the_api(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/api/v1/health",
        "/api/v1/login",
        "/api/v1/datasets",
        "/api/v1/datasets/{dataset_id}/detect",
        "/api/v1/detections",
        "/api/v1/detections/{detection_id}/reviews",
        "/api/v1/jobs/{job_id}/retry",
        "/api/v1/model-sets",
    ):
        assert path in paths
    assert client.get("/docs").status_code == 200


def test_every_path_parameter_is_declared_and_bounded(client: TestClient) -> None:
    import re

    paths = client.get("/openapi.json").json()["paths"]
    for path, operations in paths.items():
        names = set(re.findall(r"\{(\w+)\}", path))
        for method, operation in operations.items():
            declared = {p["name"]: p for p in operation.get("parameters", []) if p["in"] == "path"}
            assert set(declared) == names, (method, path)
            for name, parameter in declared.items():
                if name.endswith("_id"):
                    assert parameter["schema"]["maximum"] == 2**63 - 1, (method, path)


def test_health_says_the_pool_is_ok(client: TestClient) -> None:
    body = client.get("/api/v1/health").json()
    assert (body["job_pool_ok"], body["job_pool_restarts"]) == (True, 0)
