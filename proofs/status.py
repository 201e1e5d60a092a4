"""The fixed vocabulary of verdicts, and the record every check returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class Status(StrEnum):
    """``pass``: proved; ``fail``: disproved or violated; ``inconclusive``: neither (for
    example an inaccurate solver status); ``skipped``: not applicable or not requested."""

    PASS = "pass"
    FAIL = "fail"
    INCONCLUSIVE = "inconclusive"
    SKIPPED = "skipped"

    def __str__(self) -> str:
        return self.value


@dataclass
class CheckResult:
    """One check: a stable id, a status, a one-line reason and its evidence."""

    id: str
    status: Status
    reason: str
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "status": self.status.value, "reason": self.reason, **self.details}


def combine(statuses: list[Status]) -> Status:
    """Overall verdict: any fail → fail; else any inconclusive → inconclusive; else pass."""
    if Status.FAIL in statuses:
        return Status.FAIL
    if Status.INCONCLUSIVE in statuses:
        return Status.INCONCLUSIVE
    return Status.PASS
