"""The job kinds of this version: ingest, detect, export, refit, diagnose, simulate."""

from __future__ import annotations

from typing import Any

from app.jobs.base import JobKind
from app.services.diagnosis import finish_diagnose, plan_diagnose, run_diagnosis, store_diagnose
from app.services.export import finish_export, plan_export, store_export, write_export_files
from app.services.ingest import finish_ingest, plan_ingest, read_folder, store_ingest
from app.services.pipeline import run_pipeline
from app.services.processing import finish_detect, plan_detect, store_detect
from app.services.refit import finish_refit, plan_refit, run_refit, store_refit
from app.services.simulate import finish_simulate, plan_simulate, render_mission, store_simulate

__all__ = ["JOB_KINDS", "describe_pose_item"]


def describe_pose_item(item: Any) -> str:
    """``pose <key>`` for a detect item."""
    return f"pose {item['request']['pose_key']}"


JOB_KINDS: dict[str, JobKind] = {
    kind.name: kind
    for kind in (
        JobKind("ingest", plan_ingest, read_folder, store_ingest, finish_ingest),
        JobKind(
            "detect", plan_detect, run_pipeline, store_detect, finish_detect, describe_pose_item
        ),
        JobKind("export", plan_export, write_export_files, store_export, finish_export),
        JobKind("refit", plan_refit, run_refit, store_refit, finish_refit),
        JobKind("diagnose", plan_diagnose, run_diagnosis, store_diagnose, finish_diagnose),
        JobKind("simulate", plan_simulate, render_mission, store_simulate, finish_simulate),
    )
}
