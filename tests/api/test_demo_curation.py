"""The demo's seeded verdicts: both demo reviewers judge the same detections, with a few
disputes and one unsure, so scoring, adjudication and the curated export have data."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.core.config import Settings
from app.demo_curation import seed_demo_verdicts
from app.models import Job
from tests.factories import add_detection_rows, login, make_user, sessions


def test_seed_demo_verdicts_shares_detections_with_a_few_disputes(
    client: TestClient, settings: Settings
) -> None:
    rows = add_detection_rows(client, poses=20, residual_mm=(12.0, 4.0, 2.0, 3.0))
    for name in ("demo", "demo2"):
        make_user(client, name)
    make_user(client, "lead", role="lead")
    with sessions(client)() as session:
        job = Job(
            kind="detect",
            status="succeeded",
            params={"dataset_id": rows["dataset_id"], "model_set_id": rows["model_set_id"]},
        )
        session.add(job)
        session.commit()
        job_id = job.id

    seeded = seed_demo_verdicts(settings, [job_id], shared=12, disputes=3, poll_s=0.01)
    assert (seeded.shared, seeded.disputed, seeded.unsure) == (12, 3, 1)

    login(client, "lead")
    url = f"/api/v1/datasets/{rows['dataset_id']}/scoring"
    report = client.get(url, params={"model_set_id": rows["model_set_id"]}).json()
    (pair,) = report["agreement"]["pairs"]
    assert (pair["a"], pair["b"], pair["n_items"]) == ("demo", "demo2", 12)
    assert len(report["disagreements"]) == 3
    queue = client.get("/api/v1/adjudication", params={"dataset_id": rows["dataset_id"]}).json()
    assert sorted(item["detection"]["consensus"] for item in queue) == [
        "disputed",
        "disputed",
        "disputed",
        "unsure",
    ]
    history = client.get(f"/api/v1/datasets/{rows['dataset_id']}/audit").json()
    assert sum(e["action"] == "review" for e in history) == 24

    again = seed_demo_verdicts(settings, [job_id], shared=12, poll_s=0.01)
    assert again.shared == 0  # a second start adds nothing
