"""Background jobs: the job table is the source of truth, work runs in an Executor.

A job kind (:class:`~app.jobs.base.JobKind`) splits a job into work items, runs each item
with a picklable function in a ``concurrent.futures.Executor`` (a local process pool by
default, or any other executor) and stores each result in the
database from the runner, idempotently. :class:`~app.jobs.runner.JobRunner` claims queued
jobs, reports progress, log lines, result and error, honours cancels, and on start puts back
in the queue the jobs that were running when the server stopped: their plan leaves out the
items already stored, so nothing is done, or written, twice.
"""
