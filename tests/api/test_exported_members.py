from __future__ import annotations

import importlib
import pkgutil

import pytest

import app

MODULES = [
    "app.cli",
    "app.cli.datasets",
    "app.cli.detect",
    "app.cli.diagnose",
    "app.cli.ingest",
    "app.cli.inspect",
    "app.cli.parser",
    "app.cli.progress",
    "app.cli.refit",
    "app.cli.report_text",
    "app.cli.run",
    "app.cli.server",
    "app.cli.simulate",
    "app.demo",
    "app.core.config",
    "app.core.db",
    "app.core.errors",
    "app.core.jsonready",
    "app.core.middleware",
    "app.core.security",
    "app.core.throttle",
    "app.analysis_schemas",
    "app.jobs.base",
    "app.jobs.params",
    "app.jobs.results",
    "app.jobs.cluster",
    "app.jobs.kinds",
    "app.jobs.runner",
    "app.jobs.setup",
    "app.main",
    "app.models",
    "app.schemas",
    "app.api.deps",
    "app.api.main",
    "app.api.routes.diagnosis",
    "app.api.routes.refit",
    "app.services.catalog",
    "app.services.consistency",
    "app.services.detections",
    "app.services.diagnosis",
    "app.services.export",
    "app.services.ingest",
    "app.services.ingest_pds4",
    "app.services.jobs",
    "app.services.orientation",
    "app.services.pipeline",
    "app.services.processing",
    "app.services.model_sets",
    "app.services.refit",
    "app.services.hips_refit",
    "app.services.reviews",
    "app.services.sessions",
    "app.services.users",
    "app.services.images",
    "app.services.judgement",
    "app.services.overlays",
    "app.services.scoring",
    "app.services.summary",
    "app.services.trend",
    "app.services.queue_checks",
    "app.services.suspicion",
    "app.services.versions",
    "app.services.simulate",
    "app.web.api_docs",
    "app.web.pages",
    "app.web.refit_pages",
    "app.demo_curation",
    "app.services.adjudication",
    "app.services.audit",
    "app.services.carry_over",
    "app.services.consensus",
    "app.services.curated",
]


@pytest.mark.parametrize("name", MODULES)
def test_exported_members_exist(name: str) -> None:
    module = importlib.import_module(name)
    exported = module.__all__
    assert len(set(exported)) == len(exported)
    for member in exported:
        assert hasattr(module, member), f"{name}.{member}"


def test_every_app_module_with_all_is_checked() -> None:
    """A new module with an ``__all__`` must join MODULES, so its public names are checked."""
    with_all = set()
    for info in pkgutil.walk_packages(app.__path__, prefix="app."):
        module = importlib.import_module(info.name)
        if not info.ispkg and hasattr(module, "__all__"):
            with_all.add(info.name)
    assert with_all - set(MODULES) == set()
