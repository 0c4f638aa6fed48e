"""Schemathesis over the published OpenAPI, as a reviewer and as an admin (bounded).

Every operation gets a few generated requests (valid and invalid ones); every answer must be
no server error (< 500, except a 503 when the server is busy), and conform to the schema:
its status code declared, its content type and body as published.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.python import asgi
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from sqlalchemy import select

from app.core.security import CSRF_HEADER
from app.main import create_app
from app.models import CameraModel
from app.services.ingest import read_v1_folder, store_payload
from tests.api.conftest import make_settings
from tests.factories import PASSWORD, add_detection_rows, make_user, write_v1_dataset

EXAMPLES_PER_OPERATION = 12
TIME_LIMIT_S = 240.0
# Operations that end the fuzzing session itself are tested on their own (test_sessions.py).
SKIPPED = r"/(logout|login|users/me/password|users/\{user_id\}/logout-everywhere)$"
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    tmp = tmp_path_factory.mktemp("fuzz")
    app = create_app(make_settings(tmp, run_jobs=False, max_active_jobs=1000))
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)  # starts the app
    shim = SimpleNamespace(app=app)
    make_user(shim, "rev")  # type: ignore[arg-type]
    make_user(shim, "boss", role="admin")  # type: ignore[arg-type]
    payload = read_v1_folder(write_v1_dataset(tmp / "ds", poses=2))
    with app.state.sessions() as session:
        store_payload(session=session, payload=payload)
        session.commit()
    rows = add_detection_rows(shim, poses=3)  # type: ignore[arg-type]
    with app.state.sessions() as session:  # real model texts for the detections' model set
        texts = {
            (m.resolution, m.camera): m.model_text for m in session.scalars(select(CameraModel))
        }
        for model in session.scalars(
            select(CameraModel).where(CameraModel.model_set_id == rows["model_set_id"])
        ):
            model.model_text = texts[(model.resolution, model.camera)]
        session.commit()
    yield SimpleNamespace(app=app, schema=schema)


def _logged_in(app: Any, username: str) -> asgi.ASGIClient:
    client = asgi.get_client(app)
    token = client.get("http://testserver/api/v1/session").json()["csrf_token"]
    response = client.post(
        "http://testserver/api/v1/login",
        json={"username": username, "password": PASSWORD},
        headers={CSRF_HEADER: token},
    )
    assert response.status_code == 200, response.text
    client.headers[CSRF_HEADER] = response.json()["csrf_token"]
    return client


def _fuzz_operation(
    operation: Any, client: asgi.ASGIClient, failures: list[str], statuses: list[int]
) -> None:
    label = operation.label

    @settings(
        max_examples=EXAMPLES_PER_OPERATION,
        deadline=None,
        database=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(
        case=st.one_of(
            operation.as_strategy(GenerationMode.POSITIVE),
            operation.as_strategy(GenerationMode.NEGATIVE),
        )
    )
    def run(case: Any) -> None:
        try:
            response = case.call(session=client)
        except Exception as exc:  # raised by the app: a server error
            failures.append(f"{label} raised {type(exc).__name__}: {exc}"[:600])
            return
        statuses.append(response.status_code)
        if response.status_code == 503:
            return  # busy is an allowed answer under load
        try:
            case.validate_response(response, checks=CHECKS)
        except (Exception, BaseExceptionGroup) as exc:  # schemathesis's FailureGroup
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            failures.append(f"{label} -> {response.status_code}: {lines[:8]}")

    run()


def _fuzz(seeded: Any, username: str) -> list[str]:
    client = _logged_in(seeded.app, username)
    schema = seeded.schema.exclude(path_regex=SKIPPED)
    failures: list[str] = []
    statuses: list[int] = []
    started = time.monotonic()
    for result in schema.get_all_operations():
        operation = result.ok()
        if time.monotonic() - started > TIME_LIMIT_S:
            failures.append(f"time limit reached before {operation.label}")
            break
        _fuzz_operation(operation, client, failures, statuses)
    print(f"{username}: {len(statuses)} requests, statuses {sorted(Counter(statuses).items())}")
    assert len(statuses) >= 3 * len(list(schema.get_all_operations()))  # it really ran
    return failures


@pytest.mark.slow
@pytest.mark.parametrize("username", ["rev", "boss"])
def test_schemathesis_finds_no_server_errors_or_schema_violations(
    seeded: Any, username: str
) -> None:
    failures = _fuzz(seeded, username)
    assert failures == []
