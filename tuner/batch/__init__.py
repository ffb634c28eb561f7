"""Batch identification: many runs fitted on a Dask cluster (each alone, jointly, leave one
out, or in groups), resumable, one row per fit in ``results.parquet``."""

from .job import Job, Task, load_job
from .runner import BatchSummary, run_batch

__all__ = ["BatchSummary", "Job", "Task", "load_job", "run_batch"]
