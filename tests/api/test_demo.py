"""``kvres demo``'s seeding: a simulate job, the demo accounts, then ingest, detect, refit and
diagnose; a restart at any step finishes what is missing."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

import app.demo as demo
from app.core.config import Settings
from app.core.db import make_engine, make_session_factory
from app.demo import DEMO_ACCOUNTS, DEMO_REFITS, follow_up, seed_demo
from app.main import create_app
from app.models import Job, Review
from kvres_core.io.dataset import read_dataset
from tests.factories import login, wait_for_job


def _counts(settings: Settings) -> tuple[dict[str, int], int]:
    """(jobs by kind, reviews given, not carried over) in the demo's database."""
    engine = make_engine(settings.resolved_database_url)
    try:
        with make_session_factory(engine)() as session:
            kinds = dict(
                session.execute(select(Job.kind, func.count(Job.id)).group_by(Job.kind)).all()
            )
            return {str(k): int(n) for k, n in kinds.items()}, int(
                session.scalar(
                    select(func.count(Review.id)).where(Review.carried_from_detection_id.is_(None))
                )
                or 0
            )
    finally:
        engine.dispose()


class _Stopped(Exception):
    """The demo's process stopped (as by Ctrl+C) before it queued the refits."""


def test_seed_demo_restarted_before_the_refits_finishes_every_step_once(
    settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    seeded = seed_demo(settings, n_poses=40, seed=7, rigs=("mera",))
    assert seeded is not None
    (folder,) = seeded.folders
    assert folder.name == "mera-demo-seed7"

    def stop(*args: object, **kwargs: object) -> list[int]:
        raise _Stopped

    # the first start stops after the simulation, ingest, atlo detection and verdicts
    with monkeypatch.context() as patch:
        patch.setattr(demo, "_queue_refits", stop)
        with TestClient(create_app(settings)), pytest.raises(_Stopped):
            follow_up(settings, seeded.simulate_job_id, subset="pose", poll_s=0.05, timeout_s=600)
    kinds, reviews = _counts(settings)
    assert kinds == {"simulate": 1, "ingest": 1, "detect": 1}
    assert reviews > 0

    # the restart finds the demo's simulate job and queues only what is missing
    again = seed_demo(settings, n_poses=40, seed=7, rigs=("mera",))
    assert again == seeded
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
        # atlo, then one refit per demo window, each detected, and atlo diagnosed
        assert len(jobs.refit) == len(DEMO_REFITS) and len(jobs.diagnose) == 1
        for job_id in jobs.refit + jobs.detect + jobs.diagnose:
            assert wait_for_job(client, job_id, timeout_s=300)["status"] == "succeeded"
        sets = sorted(m["name"] for m in client.get("/api/v1/model-sets").json())
        assert sets == ["atlo", "hips", "hips2"]
        assert len(jobs.detect) == 3
        rows = client.get("/api/v1/detections", params={"limit": 1000}).json()
        assert len(rows) == 3 * 40
        for job_id in jobs.refit:
            window = client.get(f"/api/v1/jobs/{job_id}").json()["params"]
            assert window["data_sets"] == ["training"] or window["sol_max"] == 599
        diagnosis = client.get(f"/api/v1/diagnoses/{jobs.diagnose[0]}")
        assert diagnosis.status_code == 200

        for username, password, role in DEMO_ACCOUNTS:
            client.post("/api/v1/logout")
            login(client, username, password)
            assert client.get("/api/v1/session").json()["user"]["role"] == role
    kinds, seeded_reviews = _counts(settings)
    assert kinds == {"simulate": 1, "ingest": 1, "detect": 3, "refit": 2, "diagnose": 1}
    assert seeded_reviews == reviews  # the verdicts were seeded once

    # a third start waits for nothing and queues nothing
    third = seed_demo(settings, n_poses=40, seed=7, rigs=("mera",))
    assert third == seeded
    with TestClient(create_app(settings)):
        assert follow_up(settings, seeded.simulate_job_id, poll_s=0.05, timeout_s=60) == jobs
    assert _counts(settings) == (kinds, reviews)


def test_seed_demo_leaves_a_folder_of_other_datasets_alone(settings: Settings) -> None:
    from tests.factories import add_detection_rows

    with TestClient(create_app(settings)) as client:
        add_detection_rows(client, poses=2, residual_mm=(3.0,))
    assert seed_demo(settings, n_poses=40, seed=7, rigs=("mera",)) is None
    assert "simulate" not in _counts(settings)[0]


def test_the_demo_mission_renders_with_the_demo_nuisance_rates(
    settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    import kvres_core.sim as sim
    from app.services.simulate import plan_simulate, render_mission
    from kvres_core.sim import NuisanceRates

    seeded = seed_demo(settings, n_poses=40, seed=7, rigs=("mera",))
    assert seeded is not None
    engine = make_engine(settings.resolved_database_url)
    try:
        with make_session_factory(engine)() as session:
            job = session.get_one(Job, seeded.simulate_job_id)
            (item,) = plan_simulate(session, job, None).items  # type: ignore[arg-type]
    finally:
        engine.dispose()
    given: dict[str, object] = {}

    class _Result:
        path = item["folder"]

    def fake_simulate(scenario: str, **kwargs: object) -> _Result:
        given.update(kwargs)
        return _Result()

    monkeypatch.setattr(sim, "simulate", fake_simulate)
    render_mission(item)
    rates = given["nuisances"]
    assert isinstance(rates, NuisanceRates)
    for name, rate in demo.DEMO_NUISANCES.items():  # the demo's rates replace the scaled ones
        assert getattr(rates, name) == rate
    assert rates.dust == pytest.approx(1.5 * NuisanceRates().dust)  # the others: 1.5 times
    assert rates.specular > 1.5 * NuisanceRates().specular
