"""The verdict rule, in one place: a pass stands only on premises that hold in this run.

Every check of the gate lists the premises its result rests on (:class:`Premise`). Each
premise is resolved against the checks that ran (:func:`resolve`) to one of:

* ``proved``: established by a proof inside this run (the text says which);
* ``covered``: judged by another check that ran in this run and passed, named with its kind
  (``proved`` or ``sampled``: a sampled check is evidence, not a proof);
* ``declared``: stated by the configuration itself (the model in ``gains.yaml`` is the plant
  the verification is about, a controller without ``control_rate_hz`` is continuous);
* ``check_failed``: the check that judges it ran and failed (that failure already fails the
  verdict; the premise is not established, whatever the failure was about);
* ``open``: nothing in this run establishes it.

:func:`apply_rule` turns a ``pass`` with an open (or failed-check) premise into ``inconclusive``,
with a reason that names the premise and what closes it, and records the chain in the check's
``rests_on`` field; a pass whose chain contains a sampled link gets ``basis: sampled``. No
other module decides whether a pass stands.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from qverify.proofs.status import CheckResult, Status

__all__ = ["PremiseState", "Premise", "resolve", "apply_rule"]


class PremiseState(StrEnum):
    PROVED = "proved"
    COVERED = "covered"
    DECLARED = "declared"
    CHECK_FAILED = "check_failed"
    OPEN = "open"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Premise:
    """One thing a check's result rests on.

    ``proof``: non-empty when this run proved it (what proved it). ``covered_by``: the ids of
    checks that judge it, tried in order. ``declared``: it is the configuration's own
    statement. ``closes``: what the user can do when it is open.
    """

    name: str
    detail: str
    proof: str = ""
    covered_by: tuple[str, ...] = ()
    declared: bool = False
    closes: str = ""


def _kind(check: CheckResult) -> str:
    """Whether a covering check is a proof or sampled evidence (``evidence_kind`` detail)."""
    return str(check.details.get("evidence_kind", "proved"))


def resolve(premise: Premise, checks: dict[str, CheckResult]) -> dict:
    """The state of ``premise`` in this run, as a JSON-ready record."""
    record = {"name": premise.name, "detail": premise.detail}
    if premise.proof:
        return {**record, "state": PremiseState.PROVED.value, "by": premise.proof,
                "kind": "proved"}
    if premise.declared:
        return {**record, "state": PremiseState.DECLARED.value, "by": "gains.yaml",
                "kind": "declared"}
    failed = None
    for check_id in premise.covered_by:
        check = checks.get(check_id)
        if check is None:
            continue
        if check.status is Status.PASS and check.details.get("basis", "proved") != "open":
            return {**record, "state": PremiseState.COVERED.value, "by": check_id,
                    "kind": _kind(check), "status": check.status.value}
        if check.status is Status.FAIL and failed is None:
            failed = check_id
    if failed is not None:
        return {**record, "state": PremiseState.CHECK_FAILED.value, "by": failed,
                "kind": _kind(checks[failed]), "status": "fail",
                "closes": f"see the failure of {failed}"}
    tried = [
        f"{c} ({checks[c].status.value})" if c in checks else f"{c} (absent)"
        for c in premise.covered_by
    ]
    undecided = [c for c in premise.covered_by
                 if c in checks and checks[c].status is Status.INCONCLUSIVE]
    closes = premise.closes
    if undecided:
        closes = f"{undecided[0]} ran but did not decide (see its reason); or {closes}"
    return {**record, "state": PremiseState.OPEN.value,
            "by": ", ".join(tried) if tried else "", "kind": "open", "closes": closes}


def apply_rule(checks: list[CheckResult], premises: dict[str, list[Premise]]) -> list[CheckResult]:
    """Resolve every check's premises and apply the rule; returns the checks (same order).

    Checks are resolved in order, so a check may rest on an earlier check's (already ruled)
    status. A check without premises is left as it is.
    """
    by_id = {c.id: c for c in checks}
    for check in checks:
        listed = premises.get(check.id)
        if not listed:
            continue
        chain = [resolve(p, by_id) for p in listed]
        check.details["rests_on"] = chain
        blocking = [r for r in chain if r["state"] in ("open", "check_failed")]
        sampled = [r for r in chain if r["state"] == "covered" and r["kind"] != "proved"]
        if blocking:
            check.details["basis"] = "open"
        elif sampled:
            check.details["basis"] = "sampled"
        else:
            check.details["basis"] = "proved"
        if check.status is not Status.PASS:
            continue
        if blocking:
            first = blocking[0]
            if first["state"] == "check_failed":
                why = (f"{first['name']} ({first['detail']}), judged by {first['by']}, which "
                       "fails")
            else:
                why = (f"{first['name']} ({first['detail']}) is open"
                       + (f": not established by {first['by']}" if first["by"] else ""))
            closes = f"; closes it: {first['closes']}" if first.get("closes") else ""
            more = (f" (and {len(blocking) - 1} more open premise(s): "
                    + ", ".join(r["name"] for r in blocking[1:]) + ")") if len(blocking) > 1 else ""
            check.status = Status.INCONCLUSIVE
            check.reason = f"not established: rests on {why}{closes}{more}. The argument: " \
                + check.reason
        elif sampled:
            check.reason += "; rests on sampled evidence: " + ", ".join(
                f"{r['name']} ← {r['by']}" for r in sampled
            )
    return checks
