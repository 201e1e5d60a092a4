"""The verdict rule (qverify.proofs.verdict): a pass stands only on premises that hold in
this run; --no-sim skips only the Drake runs; the premises' proofs against independent
computations."""

from __future__ import annotations

import json
import math
import pathlib
import re

import numpy as np
import pytest
from qverify.proofs.status import CheckResult, Status
from qverify.proofs.suite import placement_deviation_bound
from qverify.proofs.verdict import Premise, apply_rule, resolve

from qverify.cli import main
from qverify.config import parse_config
from qverify.gate import exit_code, run_gate

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"


def _check(check_id, status=Status.PASS, kind=None, reason="argument"):
    details = {} if kind is None else {"evidence_kind": kind}
    return CheckResult(check_id, status, reason, details)


# ------------------------------------------------------------------------------ the rule


def test_open_premise_turns_a_pass_inconclusive_and_names_what_closes_it():
    claim = _check("settle_time", reason="V decays")
    premise = Premise("full_rank", "J full rank", covered_by=("falsification",),
                      closes="run the falsification")
    apply_rule([claim], {"settle_time": [premise]})
    assert claim.status is Status.INCONCLUSIVE
    assert "full_rank" in claim.reason and "run the falsification" in claim.reason
    assert claim.reason.endswith("V decays")  # the argument is kept
    assert claim.details["basis"] == "open"
    assert claim.details["rests_on"][0]["state"] == "open"


def test_sampled_cover_keeps_the_pass_and_says_it_is_sampled():
    claim = _check("settle_time")
    runs = _check("falsification", kind="sampled")
    apply_rule([claim, runs], {"settle_time": [Premise("full_rank", "J", covered_by=(
        "falsification",))]})
    assert claim.status is Status.PASS
    assert claim.details["basis"] == "sampled"
    assert "sampled evidence: full_rank ← falsification" in claim.reason
    record = claim.details["rests_on"][0]
    assert (record["state"], record["by"], record["kind"]) == ("covered", "falsification",
                                                               "sampled")


def test_a_failed_covering_check_does_not_cover():
    claim = _check("roa_envelope")
    runs = _check("falsification", Status.FAIL, kind="sampled")
    apply_rule([claim, runs], {"roa_envelope": [Premise("within_joint_box", "box", covered_by=(
        "falsification",))]})
    assert claim.status is Status.INCONCLUSIVE
    assert claim.details["rests_on"][0]["state"] == "check_failed"
    assert "falsification, which fails" in claim.reason


@pytest.mark.parametrize("status", [Status.SKIPPED, Status.INCONCLUSIVE, Status.NOT_APPLICABLE])
def test_only_a_pass_covers(status):
    claim = _check("roa_envelope")
    apply_rule([claim, _check("falsification", status)], {"roa_envelope": [
        Premise("full_rank", "J", covered_by=("falsification",))]})
    assert claim.status is Status.INCONCLUSIVE


def test_proved_and_declared_premises_keep_a_proved_basis():
    claim = _check("roa_envelope")
    apply_rule([claim], {"roa_envelope": [
        Premise("full_rank", "J", proof="tube"), Premise("exact_model", "M", declared=True)]})
    assert claim.status is Status.PASS and claim.details["basis"] == "proved"
    assert [r["state"] for r in claim.details["rests_on"]] == ["proved", "declared"]


def test_a_claim_resting_on_an_earlier_inconclusive_claim_is_inconclusive():
    region = _check("roa_envelope")
    settle = _check("settle_time")
    premises = {
        "roa_envelope": [Premise("full_rank", "J", covered_by=("falsification",))],
        "settle_time": [Premise("certified_region", "R", covered_by=("roa_envelope",))],
    }
    apply_rule([region, settle], premises)
    assert region.status is Status.INCONCLUSIVE and settle.status is Status.INCONCLUSIVE


def test_fail_is_never_upgraded():
    claim = _check("roa_envelope", Status.FAIL)
    apply_rule([claim], {"roa_envelope": [Premise("full_rank", "J", proof="tube")]})
    assert claim.status is Status.FAIL


def test_resolve_reports_absent_covering_checks():
    record = resolve(Premise("x", "d", covered_by=("falsification",)), {})
    assert record["state"] == "open" and "absent" in record["by"]


# ------------------------------------------------------------------ the gate, end to end


def _config(name: str, **replace_text):
    text = (EXAMPLES / name).read_text(encoding="utf-8")
    for old, new in replace_text.items():
        assert old in text
        text = text.replace(old, new)
    return parse_config(text, f"examples/{name}", EXAMPLES)


@pytest.fixture(scope="module")
def wrist_no_sim():
    return run_gate(_config("puma560_rmrc_wrist_singularity.yaml"), simulate=False,
                    empirical_samples=0, falsify_runs=400)


def test_wrist_singularity_example_fails_without_simulation(wrist_no_sim):
    by_id = {c.id: c for c in wrist_no_sim.checks}
    assert by_id["falsification"].status is Status.FAIL
    assert "singularity" in by_id["falsification"].reason
    # The proofs' passes do not stand on a premise the falsification contradicts.
    for claim in ("roa_envelope", "settle_time"):
        assert by_id[claim].status is Status.INCONCLUSIVE, by_id[claim].reason
    assert exit_code([wrist_no_sim]) == 1


def test_without_falsification_the_proofs_are_inconclusive_and_say_why():
    result = run_gate(_config("puma560_rmrc_wrist_singularity.yaml"), simulate=False,
                      empirical_samples=0, falsify=False)
    by_id = {c.id: c for c in result.checks}
    assert by_id["falsification"].status is Status.SKIPPED
    settle = by_id["settle_time"]
    assert settle.status is Status.INCONCLUSIVE
    names = {r["name"]: r for r in settle.details["rests_on"]}
    assert names["full_rank"]["state"] == "open"
    assert "--no-falsify" in names["full_rank"]["closes"]
    assert result.verdict is Status.INCONCLUSIVE and exit_code([result]) == 3


def test_the_cli_flag_reaches_the_gate(capsys):
    code = main(["check", "examples/puma560_rmrc_wrist_singularity.yaml", "--no-sim",
                 "--no-falsify", "--samples", "0", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 3 and report["verdict"] == "inconclusive"
    chain = {a["name"]: a for a in report["assumptions"]}
    assert chain["full_rank"]["state"] == "open"
    assert "settle_time" in chain["full_rank"]["checks"]


def test_passing_example_rests_on_named_sampled_checks_and_never_says_proved():
    result = run_gate(_config("puma560_rmrc.yaml"), simulate=False, empirical_samples=0,
                      falsify_runs=300)
    assert result.verdict is Status.PASS
    for check in result.checks:
        if check.details.get("basis") == "sampled" and check.status is Status.PASS:
            # "proved" never stands next to a claim with a sampled link in its chain.
            assert not re.search(r"(?<!not )\bproved\b", check.reason), check
            assert "sampled evidence" in check.reason
    settle = next(c for c in result.checks if c.id == "settle_time")
    assert settle.details["basis"] in ("sampled", "proved")
    by_name = {r["name"]: r for r in settle.details["rests_on"]}
    if not by_name["full_rank"]["state"] == "proved":
        assert by_name["full_rank"] == {**by_name["full_rank"], "state": "covered",
                                        "by": "falsification", "kind": "sampled"}


def test_model_error_without_mismatch_is_skipped_with_its_margin(wrist_no_sim):
    model = next(c for c in wrist_no_sim.checks if c.id == "model_error")
    assert model.status is Status.SKIPPED
    assert "payload factor" in model.reason and "(proved)" not in model.reason
    speed = next(i for i in model.details["ingredients"] if i["name"] == "joint_speed_bound")
    assert speed["proved"] is False and speed["premise"] is True


# --------------------------------------------------------- premises proved, independently


def test_singular_start_fails_singularity_margin_naming_the_configuration():
    wrist_singular = "start_q: [0, 0.7854, -3.1416, 0, 0, 0]"  # qn with q5 = 0
    config = _config("puma560_rmrc.yaml", **{"start_q: qn": wrist_singular})
    result = run_gate(config, simulate=False, empirical_samples=0, falsify=False)
    margin = next(c for c in result.checks if c.id == "singularity_margin")
    assert margin.status is Status.FAIL
    assert "start configuration" in margin.reason and "σ_min" in margin.reason
    assert result.verdict is Status.FAIL


def test_placement_bound_holds_for_continuation_starts():
    """Every start reached from start_q by the least-norm continuation lies within the
    proved bound: checked by integrating that continuation independently (fine RK4 on
    ``q' = J^+ x'``)."""
    from qverify.proofs.full_rank import jacobian_lipschitz

    from qverify.arms import load_arm
    from qverify.quaternion import (
        quaternion_conjugate,
        quaternion_from_axis_angle,
        quaternion_product,
    )

    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    sigma0 = float(np.linalg.svd(chain.jacobian(q0), compute_uv=False)[-1])
    lipschitz = jacobian_lipschitz(chain)
    # Inside the bound's reach: D < σ_0² / (2L) (about 5 mm here).
    position, angle = 0.002, math.radians(0.2)
    bound = placement_deviation_bound(sigma0, lipschitz, position, angle)
    assert math.isfinite(bound)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(6):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        velocity = np.concatenate([position * direction, angle * axis])  # base-frame twist

        def rate(q, velocity=velocity):
            return np.linalg.pinv(chain.jacobian(q)) @ velocity

        q = q0.copy()
        steps = 200
        for _ in range(steps):
            h = 1.0 / steps
            k1 = rate(q)
            k2 = rate(q + h / 2 * k1)
            k3 = rate(q + h / 2 * k2)
            k4 = rate(q + h * k3)
            q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        # The end pose is the start the envelope describes (independent FK check).
        p0, xi0 = chain.forward_kinematics(q0)
        p1, xi1 = chain.forward_kinematics(q)
        assert np.allclose(p1 - p0, position * direction, atol=1e-6)
        turn = quaternion_product(xi1, quaternion_conjugate(xi0))
        expected = quaternion_from_axis_angle(axis, angle)
        assert min(np.linalg.norm(turn - expected), np.linalg.norm(turn + expected)) < 1e-6
        worst = max(worst, float(np.linalg.norm(q - q0)))
    assert worst <= bound
    assert bound < 20 * worst  # and it is not vacuous


def test_placement_bound_is_infinite_when_the_envelope_is_too_large():
    assert placement_deviation_bound(0.1, 5.0, 1.0, 0.0) == math.inf
    assert placement_deviation_bound(0.1, 5.0, 0.0, 0.0) == 0.0
    # Small errors: the bound tends to D / σ_0 (the local inverse).
    d = 1e-6
    assert placement_deviation_bound(0.5, 3.0, d, 0.0) == pytest.approx(d / 0.5, rel=1e-5)


@pytest.mark.parametrize("sigma, lipschitz, distance", [(0.3, 4.0, 0.01), (0.2, 5.0, 0.0039)])
def test_placement_bound_is_the_root_of_its_comparison_equation(sigma, lipschitz, distance):
    """Residual of ``σ_0 ℓ − L ℓ²/2 = D`` at the bound (the nonlinear term matters here)."""
    bound = placement_deviation_bound(sigma, lipschitz, distance, 0.0)
    assert sigma * bound - lipschitz * bound**2 / 2 == pytest.approx(distance, rel=1e-9)
    assert bound > distance / sigma * 1.05


def test_sampled_sigma_above_the_margin_but_unproved_is_inconclusive():
    """The required margin between the proved bound and the sampled minimum: not a pass."""
    probe = run_gate(_config("puma560_rmrc.yaml"), simulate=False, empirical_samples=0,
                     falsify=False)
    proved = probe.certificate["sigma_path_proved"]
    sampled = probe.certificate["min_singularity_margin_sampled"]
    assert 0 < proved < sampled
    between = f"min_singularity_margin: {0.5 * (proved + sampled):.6f}"
    result = run_gate(_config("puma560_rmrc.yaml", **{"min_singularity_margin: 0.02": between}),
                      simulate=False, empirical_samples=0, falsify=False)
    margin = next(c for c in result.checks if c.id == "singularity_margin")
    assert margin.status is Status.INCONCLUSIVE, margin.reason
    assert "proved lower bound" in margin.reason


def test_an_undecided_covering_check_is_named_in_what_closes_the_premise():
    claim = _check("roa_envelope")
    runs = _check("falsification", Status.INCONCLUSIVE, kind="sampled")
    apply_rule([claim, runs], {"roa_envelope": [Premise(
        "full_rank", "J", covered_by=("falsification",), closes="shrink the envelope")]})
    assert claim.status is Status.INCONCLUSIVE
    assert "falsification ran but did not decide" in claim.details["rests_on"][0]["closes"]
