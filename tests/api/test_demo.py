"""``kvres demo``'s seeding: a simulate job, the demo accounts, then ingest, detect, refit."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.core.config import Settings
from app.demo import DEMO_ACCOUNTS, DEMO_REFITS, follow_up, seed_demo
from app.main import create_app
from kvres_core.io.dataset import read_dataset
from tests.factories import login, wait_for_job


def test_seed_demo_simulates_ingests_detects_and_refits_once(settings: Settings) -> None:
    seeded = seed_demo(settings, n_poses=40, seed=7, rigs=("mera",))
    assert seeded is not None
    (folder,) = seeded.folders
    assert folder.name == "mera-demo-seed7"

    with TestClient(create_app(settings)) as client:
        jobs = follow_up(
            settings, seeded.simulate_job_id, subset="pose", poll_s=0.05, timeout_s=600
        )
        dataset = read_dataset(folder)
        assert len(dataset.poses) == 40 and not dataset.problems
        sols = [p.sol for p in dataset.poses]
        assert min(sols) < 160 <= max(sols)  # half resolution before sol 160, full after
        assert {p.resolution for p in dataset.poses} == {"half", "full"}
        assert len(jobs.ingest) == 1
        admin, password, _ = next(a for a in DEMO_ACCOUNTS if a[2] == "admin")
        login(client, admin, password)
        simulate = client.get(f"/api/v1/jobs/{seeded.simulate_job_id}").json()
        assert (simulate["progress_done"], simulate["progress_total"]) == (1, 1)
        # atlo, then one refit per demo window, each detected
        assert len(jobs.refit) == len(DEMO_REFITS)
        for job_id in jobs.refit + jobs.detect:
            assert wait_for_job(client, job_id, timeout_s=300)["status"] == "succeeded"
        sets = sorted(m["name"] for m in client.get("/api/v1/model-sets").json())
        assert sets == ["atlo", "hips", "hips2"]
        assert len(jobs.detect) == 3
        rows = client.get("/api/v1/detections", params={"limit": 1000}).json()
        assert len(rows) == 3 * 40
        for job_id in jobs.refit:
            window = client.get(f"/api/v1/jobs/{job_id}").json()["params"]
            assert window["data_sets"] == ["training"] or window["sol_max"] == 599

        for username, password, role in DEMO_ACCOUNTS:
            client.post("/api/v1/logout")
            login(client, username, password)
            assert client.get("/api/v1/session").json()["user"]["role"] == role

    # a second start reuses the data: nothing is simulated or queued again
    assert seed_demo(settings, n_poses=40, seed=7, rigs=("mera",)) is None
