"""``kvres demo``'s seeding: a simulated mission, the demo accounts, ingest and detect jobs."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.core.config import Settings
from app.demo import DEMO_ACCOUNTS, queue_detections, seed_demo
from app.main import create_app
from kvres_core.dataset import read_dataset
from tests.factories import login, wait_for_job


def test_seed_demo_simulates_ingests_and_detects_once(settings: Settings) -> None:
    seeded = seed_demo(settings, n_poses=3, seed=7, rigs=("mera",), workers=1)
    assert seeded is not None
    (folder,) = seeded.folders
    assert folder.name == "mera-demo-seed7"
    dataset = read_dataset(folder)
    assert len(dataset.poses) == 3 and not dataset.problems
    assert len(seeded.ingest_job_ids) == 1

    with TestClient(create_app(settings)) as client:
        detect_ids = queue_detections(settings, seeded.ingest_job_ids, poll_s=0.05, timeout_s=60)
        # one detect job per model set of the mission
        assert len(detect_ids) == len(dataset.model_sets) >= 1
        admin, password, _ = next(a for a in DEMO_ACCOUNTS if a[2] == "admin")
        login(client, admin, password)
        for job_id in detect_ids:
            assert wait_for_job(client, job_id, timeout_s=120)["status"] == "succeeded"
        rows = client.get("/api/v1/detections", params={"limit": 500}).json()
        assert len(rows) == 3 * len(dataset.model_sets)

        # every demo account logs in; the two reviewers are distinct reviewers
        reviewers = [a for a in DEMO_ACCOUNTS if a[2] == "reviewer"]
        assert len(reviewers) >= 2
        for username, password, role in DEMO_ACCOUNTS:
            client.post("/api/v1/logout")
            login(client, username, password)
            assert client.get("/api/v1/session").json()["user"]["role"] == role

    # a second start reuses the data: nothing is simulated or queued again
    assert seed_demo(settings, n_poses=3, seed=7, rigs=("mera",), workers=1) is None
