"""Job parameters are checked on creation and stored as given; results are checked by kind."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.core.errors import AppError
from app.jobs.kinds import JOB_KINDS
from app.jobs.params import JOB_PARAMS, DatasetJobParams, RefitParams, SimulateParams, job_params
from app.jobs.results import JOB_RESULTS, check_job_result
from app.models import Job
from app.services.jobs import create_job

REFIT = {
    "dataset_id": 1,
    "model_set_id": 2,
    "subset": "pose+intrinsics",
    "weights": "unity",
    "loss": "linear",
    "name": "hips",
    "sol_min": None,
    "sol_max": 40,
    "data_sets": None,
    "resolution": None,
    "target_m": None,
}


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


def _create(sessions: sessionmaker[Session], kind: str, params: object) -> dict[str, object]:
    with sessions() as session:
        job = create_job(
            session=session,
            kind=kind,
            params=params,  # type: ignore[arg-type]
            user=None,
            kinds=list(JOB_KINDS),
        )
        session.commit()
        stored = session.get_one(Job, job.id).params
    return dict(stored)


def test_every_job_kind_has_parameter_and_result_models() -> None:
    assert sorted(JOB_PARAMS) == sorted(JOB_KINDS) == sorted(JOB_RESULTS)


@pytest.mark.parametrize(
    ("kind", "params", "detail"),
    [
        (
            "refit",
            {**REFIT, "subset": "everything"},
            "refit job parameter subset: Input should be 'pose', 'pose+intrinsics' or 'all'",
        ),
        (
            "detect",
            {"dataset_id": 0, "model_set_id": 1},
            "detect job parameter dataset_id: Input should be greater than or equal to 1",
        ),
        ("ingest", {"name": "x"}, "ingest job parameter path: Field required"),
        (
            "export",
            {"dataset_id": 1, "model_set_id": 1, "model_sets": [1]},
            "export job parameter model_sets: Extra inputs are not permitted",
        ),
        (
            "simulate",
            {"missions": [{"rig": "mer1", "folder": "f", "n_poses": 0, "seed": 1}]},
            "simulate job parameter missions.0.n_poses: Input should be greater than or equal to 1",
        ),
        (
            "simulate",
            {
                "missions": [
                    {"rig": "mera", "folder": "f", "n_poses": 4, "seed": 1, "effects": ["warp:x=1"]}
                ]
            },
            "simulate job parameter missions.0.effects: Value error, effect 'warp:x=1':",
        ),
        (
            "simulate",
            {
                "missions": [{"rig": "mera", "folder": "f", "n_poses": 4, "seed": 1}],
                "nuisance_rates": {"glare": 0.3},
            },
            "simulate job parameter nuisance_rates: Value error, no nuisance 'glare'; expected "
            "one of specular, saturation,",
        ),
        (
            "simulate",
            {
                "missions": [{"rig": "mera", "folder": "f", "n_poses": 4, "seed": 1}],
                "nuisance_rates": {"specular": 1.5},
            },
            "simulate job parameter nuisance_rates: Value error, the rate of specular is 1.5, "
            "expected 0..1",
        ),
    ],
)
def test_create_job_with_bad_params_names_the_field(
    sessions: sessionmaker[Session], kind: str, params: dict[str, object], detail: str
) -> None:
    with pytest.raises(AppError) as caught:
        _create(sessions, kind, params)
    assert (caught.value.status, caught.value.code) == (422, "bad_job_params")
    assert caught.value.detail.startswith(detail)


def test_create_job_stores_the_keys_given(sessions: sessionmaker[Session]) -> None:
    assert _create(sessions, "ingest", {"path": "/data/x", "name": "x"}) == {
        "path": "/data/x",
        "name": "x",
    }
    assert _create(sessions, "refit", REFIT) == REFIT
    model = DatasetJobParams(dataset_id=3, model_set_id=4)
    assert _create(sessions, "diagnose", model) == {"dataset_id": 3, "model_set_id": 4}


def test_create_job_of_another_kind_stores_its_params_unchecked(
    sessions: sessionmaker[Session],
) -> None:
    with sessions() as session:
        job = create_job(
            session=session, kind="squares", params={"n": 3}, user=None, kinds=["squares"]
        )
        assert job.params == {"n": 3}


def test_job_params_reads_a_stored_row(sessions: sessionmaker[Session]) -> None:
    stored = {"missions": [{"rig": "mer1", "folder": "/d/m", "n_poses": 5, "seed": 7}]}
    job = Job(kind="simulate", params=stored)
    params = job_params(job, SimulateParams)
    assert (params.missions[0].folder, params.nuisance_scale) == ("/d/m", 1.0)
    assert job_params(Job(kind="refit", params=REFIT), RefitParams).sol_max == 40


def test_check_job_result_keeps_the_result_and_refuses_a_wrong_one() -> None:
    result = {"ingest_jobs": {"/d/m": 4}, "kept_from_an_earlier_version": [1, 2.0]}
    assert check_job_result("simulate", result) == result
    assert check_job_result("squares", {"sum": 30}) == {"sum": 30}
    assert check_job_result("ingest", {}) == {}
    with pytest.raises(ValidationError, match="ingest_jobs"):
        check_job_result("simulate", {"ingest_jobs": {"/d/m": "four"}})
    with pytest.raises(ValidationError, match="detections"):
        check_job_result("detect", {"dataset_id": 1, "model_set_id": 1})
