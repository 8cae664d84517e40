"""The service's settings (``graspdb serve`` options)."""

from __future__ import annotations

import os
from dataclasses import dataclass

DEFAULT_TIME_LIMIT = 60.0  # [s] the CLI's default search budget
DEFAULT_GRACE = 5.0  # [s] past the time limit before a request is abandoned
DEFAULT_MAX_BODY = 1 << 20  # [bytes] a task is ~1 kB; obstacles make it grow slowly


@dataclass(frozen=True)
class ServiceConfig:
    """What one ``graspdb serve`` process runs with.

    db_url : resolved database URL (the workers open it themselves)
    workers : planner processes;  queue : requests that may wait for a free worker
    time_limit : default and maximum search budget per request [s]
    grace : extra seconds a worker gets past its time limit before it is killed and
        replaced (the planner checks its clock between steps, not inside one)
    max_body : largest request body accepted [bytes]
    """

    db_url: str
    workers: int = 0  # 0: os.cpu_count()
    queue: int | None = None  # None: as many as workers
    time_limit: float = DEFAULT_TIME_LIMIT
    grace: float = DEFAULT_GRACE
    max_body: int = DEFAULT_MAX_BODY

    @property
    def n_workers(self) -> int:
        return self.workers if self.workers > 0 else (os.cpu_count() or 1)

    @property
    def n_queue(self) -> int:
        return self.n_workers if self.queue is None else self.queue
