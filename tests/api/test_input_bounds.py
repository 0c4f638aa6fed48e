"""Input that used to give 500s: oversized integers, odd digits, negative limits, bad usernames,
an open redirect after login; and the security headers of every answer."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.core.middleware import CONTENT_SECURITY_POLICY
from tests.factories import add_detection_rows, login, make_user


@pytest.fixture
def reviewer(client: TestClient) -> TestClient:
    make_user(client, "rev")
    login(client, "rev")
    return client


@pytest.mark.parametrize(
    "url",
    [
        f"/api/v1/jobs/{2**63}",
        f"/api/v1/detections/{2**64}",
        "/api/v1/datasets/%C2%B9",  # '¹', a digit to str.isdigit but not to int()
        "/api/v1/poses/0",
        f"/api/v1/detections?dataset_id={2**63}",
        f"/api/v1/detections?offset={2**70}",
        "/api/v1/detections?limit=-1",
        "/api/v1/detections?limit=100000",
        "/api/v1/jobs?limit=0",
        f"/api/v1/trend?model_set_id={2**63}",
        "/api/v1/datasets/{dataset_id}/poses?sol_min=" + str(10**30),
        "/api/v1/datasets/{dataset_id}/poses?offset=-1",
    ],
)
def test_out_of_range_numbers_are_422_not_500(reviewer: TestClient, url: str) -> None:
    rows = add_detection_rows(reviewer, poses=1)
    response = reviewer.get(url.replace("{dataset_id}", str(rows["dataset_id"])))
    assert response.status_code == 422, response.text
    assert isinstance(response.json()["detail"], list)


def test_limit_is_capped_by_the_schema(reviewer: TestClient) -> None:
    add_detection_rows(reviewer, poses=3)
    assert len(reviewer.get("/api/v1/detections?limit=2").json()) == 2
    response = reviewer.get("/api/v1/detections?limit=-1")
    assert response.status_code == 422


def test_an_oversized_id_in_a_body_is_422(reviewer: TestClient) -> None:
    rows = add_detection_rows(reviewer, poses=1)
    response = reviewer.post(
        f"/api/v1/datasets/{rows['dataset_id']}/detect", json={"model_set_id": 2**64}
    )
    assert response.status_code == 422


@pytest.mark.parametrize("username", ["a\tb", "nul\x00name", " lead", "", "x" * 65, "é"])
def test_bad_usernames_are_refused_with_422(client: TestClient, username: str) -> None:
    make_user(client, "boss", role="admin")
    login(client, "boss")
    body = {"username": username, "password": "long enough", "role": "reviewer"}
    response = client.post("/api/v1/users", json=body)
    assert response.status_code == 422, response.text


def test_good_usernames_are_accepted(client: TestClient) -> None:
    make_user(client, "boss", role="admin")
    login(client, "boss")
    for name in ("ada", "bea.smith", "c_d-e@lab", "X9"):
        body = {"username": name, "password": "long enough", "role": "reviewer"}
        assert client.post("/api/v1/users", json=body).status_code == 201


@pytest.mark.parametrize(
    "target",
    [
        "/\\evil.example/x",
        "//evil.example/x",
        "https://evil.example/",
        "/\t/evil.example",
        "/\n/evil.example",
        "javascript:alert(1)",
        "\\\\evil.example",
    ],
)
def test_login_next_is_only_ever_a_same_site_path(client: TestClient, target: str) -> None:
    page = client.get("/login", params={"next": target}).text
    assert 'data-next="/"' in page


def test_login_next_keeps_a_same_site_path(client: TestClient) -> None:
    page = client.get("/login", params={"next": "/review?dataset=2"}).text
    assert 'data-next="/review?dataset=2"' in page


@pytest.mark.parametrize(
    "url", ["/login", "/api/v1/health", "/api/v1/session", "/static/js/login.js"]
)
def test_every_answer_has_the_security_headers(client: TestClient, url: str) -> None:
    headers = client.get(url).headers
    assert headers["content-security-policy"] == CONTENT_SECURITY_POLICY
    assert "script-src 'self'" in CONTENT_SECURITY_POLICY
    assert "unsafe-inline" not in CONTENT_SECURITY_POLICY
    assert "frame-ancestors 'none'" in CONTENT_SECURITY_POLICY
    assert headers["x-frame-options"] == "DENY"
    assert headers["x-content-type-options"] == "nosniff"
    assert headers["referrer-policy"] == "same-origin"
