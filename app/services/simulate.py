"""The ``simulate`` job: render simulated missions (:func:`kvres_core.sim.simulate`) into
dataset folders, one item per mission, and queue an ingest job for each folder it finished.

Params: ``{"missions": [{"rig", "folder", "n_poses", "seed", "effects"}, ...],
"nuisance_scale": 1.0, "nuisance_rates": {"specular": 0.3}}`` (``nuisance_rates``: optional
rates that replace the scaled ones; ``effects``: optional, written as for
``kvres simulate --effect``); result: ``{"ingest_jobs": {folder: job id}}``. A restarted job
renders only the missions whose ingest job it has not queued yet.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.jobs.base import JobContext, Plan, StoreOutcome
from app.jobs.params import SimulateParams, job_params
from app.models import Job
from app.services.jobs import create_job

__all__ = ["finish_simulate", "plan_simulate", "render_mission", "store_simulate"]


def _queued(job: Job) -> dict[str, int]:
    return dict((job.result or {}).get("ingest_jobs", {}))


def plan_simulate(session: Session, job: Job, context: JobContext) -> Plan:
    """One item per mission not yet rendered and queued for ingest."""
    params = job_params(job, SimulateParams)
    missions = [m.model_dump() for m in params.missions]
    queued = _queued(job)
    items = [
        {**m, "nuisance_scale": params.nuisance_scale, "nuisance_rates": params.nuisance_rates}
        for m in missions
        if m["folder"] not in queued
    ]
    names = ", ".join(f"{m['rig']} ({m['n_poses']} poses)" for m in items)
    return Plan(
        items=items,
        total=len(missions),
        done=len(missions) - len(items),
        log=[f"rendering {names}"] if items else [],
    )


def render_mission(item: dict[str, Any]) -> dict[str, Any]:
    """Job work function: render one mission; its folder and the time it took."""
    from kvres_core.sim import simulate
    from kvres_core.sim.scenario import NuisanceRates

    started = time.perf_counter()
    result = simulate(
        "mission",
        seed=int(item["seed"]),
        out_dir=item["folder"],
        n_poses=int(item["n_poses"]),
        rig=item["rig"],
        effects=tuple(item.get("effects", ())),
        nuisances=replace(
            NuisanceRates().scaled(float(item["nuisance_scale"])),
            **{k: float(v) for k, v in item.get("nuisance_rates", {}).items()},
        ),
    )
    return {"folder": str(result.path), "seconds": time.perf_counter() - started}


def store_simulate(
    session: Session, job: Job, item: dict[str, Any], result: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Queue the ingest job of the rendered folder (once)."""
    queued = _queued(job)
    folder = result["folder"]
    if folder not in queued:
        ingest = create_job(
            session=session,
            kind="ingest",
            params={"path": folder, "name": Path(folder).name},
            user=None,
            kinds=("ingest",),
        )
        queued[folder] = ingest.id
        job.result = {"ingest_jobs": queued}
    return StoreOutcome(
        log=[
            f"rendered {item['rig']}: {item['n_poses']} poses in {result['seconds']:.0f} s; "
            f"queued ingest job {queued[folder]}"
        ]
    )


def finish_simulate(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return {"ingest_jobs": _queued(job)}
