"""Mutation testing of the verdict's guards: apply each planted bug, run the tests that
should catch it, and report which mutants the suite kills.

    .venv/bin/python benchmarks/mutants.py            # every mutant (make mutants)
    .venv/bin/python benchmarks/mutants.py -k verdict # those whose name contains "verdict"
    .venv/bin/python benchmarks/mutants.py --list

Each mutant replaces one exact snippet of one source file (the snippet must occur exactly
once, or the mutant is reported ``stale`` and the run fails: a guard moved and its mutant must
move with it). Files are mutated in place and restored byte for byte afterwards, also on
Ctrl-C; a file with uncommitted changes is refused, so nobody's work is overwritten. A mutant
is ``killed`` when its tests fail, ``survived`` when they pass. Exit code 0 only when every
mutant is killed. Not part of CI: it runs the listed tests once per mutant (minutes).

New guards join :data:`MUTANTS` with the tests that defend them.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time
from dataclasses import dataclass

ROOT = pathlib.Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    original: str
    mutated: str
    tests: tuple[str, ...]
    what: str


MUTANTS = (
    # --- gain conditions (proofs/gain_conditions.py)
    Mutant(
        "sdp_recheck_off", "proofs/gain_conditions.py",
        "return lambda_min is not None and lambda_min > 0.0 and lambda_min >= margin - 1e-9 "
        "* scale",
        "return lambda_min is not None",
        ("tests/test_gain_conditions_decided.py",),
        "an SDP answer that fails its numpy re-check is accepted",
    ),
    Mutant(
        "sdp_agreement_loose", "proofs/gain_conditions.py",
        "AGREEMENT = 1e-6  # relative agreement",
        "AGREEMENT = 0.5  # relative agreement",
        ("tests/test_gain_conditions_decided.py",),
        "a solver answer off the closed form counts as agreeing",
    ),
    # --- sampled data (proofs/sampled_data.py)
    Mutant(
        "unit_circle_inclusive", "proofs/sampled_data.py",
        "    if radius < 1.0 - tolerance:",
        "    if radius < 1.0 + tolerance:",
        ("tests/test_sampled_data_guards.py",),
        "a pole within round-off of the unit circle counts as stable",
    ),
    # --- falsification (proofs/falsify.py)
    Mutant(
        "falsify_torque_150", "proofs/falsify.py",
        "EFFORT_TOLERANCE = 1e-9",
        "EFFORT_TOLERANCE = 0.5",
        ("tests/test_falsify_guards.py",),
        "a commanded torque up to 150 % of the limit is accepted",
    ),
    Mutant(
        "falsify_sigma_half", "proofs/falsify.py",
        "        if sigma[b] < setup.min_singularity_margin:",
        "        if sigma[b] < 0.5 * setup.min_singularity_margin:",
        ("tests/test_falsify_guards.py",),
        "σ_min between half the margin and the margin is accepted",
    ),
    Mutant(
        "falsify_confirmation_off", "proofs/falsify.py",
        "        fine_verdicts = [finest.get(b, (None, True, None)) for b in batch]",
        "        fine_verdicts = [(\"planted\", True, None) for b in batch]",
        ("tests/test_falsify_guards.py",),
        "a candidate the finer steps do not reproduce still counts",
    ),
    Mutant(
        "falsify_velocity_ignored", "proofs/falsify.py",
        "VELOCITY_TOLERANCE = 1e-9",
        "VELOCITY_TOLERANCE = 1e9",
        ("tests/test_falsify_guards.py",),
        "joint velocity limits are not judged",
    ),
    Mutant(
        "falsify_rise_loose", "proofs/falsify.py",
        "RISE_TOLERANCE = 1e-7",
        "RISE_TOLERANCE = 1e-2",
        ("tests/test_falsify_guards.py",),
        "a rise of V inside the certified set below 1 % is ignored",
    ),
    # --- the verdict (proofs/status.py, qverify/gate.py, proofs/verdict.py)
    Mutant(
        "exit_code_inconclusive_first", "qverify/gate.py",
        "    if Status.FAIL in verdicts:\n        return EXIT_FAIL\n"
        "    if Status.INCONCLUSIVE in verdicts:\n        return EXIT_INCONCLUSIVE\n",
        "    if Status.INCONCLUSIVE in verdicts:\n        return EXIT_INCONCLUSIVE\n"
        "    if Status.FAIL in verdicts:\n        return EXIT_FAIL\n",
        ("tests/test_verdict_guards.py",),
        "an inconclusive file hides a failing one in the exit code",
    ),
    Mutant(
        "combine_inconclusive_first", "proofs/status.py",
        "    if Status.FAIL in statuses:\n        return Status.FAIL\n"
        "    if Status.INCONCLUSIVE in statuses:\n        return Status.INCONCLUSIVE\n",
        "    if Status.INCONCLUSIVE in statuses:\n        return Status.INCONCLUSIVE\n"
        "    if Status.FAIL in statuses:\n        return Status.FAIL\n",
        ("tests/test_verdict_guards.py",),
        "an inconclusive check hides a failing one in the verdict",
    ),
    Mutant(
        "open_premise_passes", "proofs/verdict.py",
        "        if blocking:\n            first = blocking[0]",
        "        if False:\n            first = blocking[0]",
        ("tests/test_verdict_rule.py",),
        "a pass with an open premise stands",
    ),
    Mutant(
        "failed_check_covers", "proofs/verdict.py",
        '        if check.status is Status.PASS and check.details.get("basis", "proved") '
        '!= "open":',
        "        if check.status in (Status.PASS, Status.FAIL):",
        ("tests/test_verdict_rule.py",),
        "a failed covering check still covers its premise",
    ),
    Mutant(
        "no_sim_skips_falsification", "qverify/gate.py",
        "        if falsify:\n            say(",
        "        if falsify and simulate:\n            say(",
        ("tests/test_verdict_rule.py::test_wrist_singularity_example_fails_without_simulation",),
        "--no-sim also skips the falsification (the wrist singularity passes)",
    ),
    Mutant(
        "sampled_path_sigma_passes", "proofs/suite.py",
        "    if proved > 0 and proved >= required:",
        "    if sampled > 0 and sampled >= required:",
        ("tests/test_verdict_rule.py",),
        "singularity_margin passes on the sampled σ_min",
    ),
    Mutant(
        "placement_bound_local_only", "proofs/suite.py",
        "    return 2.0 * distance / (sigma_start + math.sqrt(discriminant)) * (1 + 1e-12)",
        "    return distance / sigma_start",
        ("tests/test_verdict_rule.py::test_placement_bound_holds_for_continuation_starts",
         "tests/test_verdict_rule.py::test_placement_bound_is_the_root_of_its_comparison_equation"),
        "the placement bound drops its nonlinear term",
    ),
    Mutant(
        "model_error_speed_proved", "proofs/model_error.py",
        "        \"joint_speed_bound\", speed, False,",
        "        \"joint_speed_bound\", speed, bool(np.isfinite(speed)),",
        ("tests/test_verdict_rule.py::test_model_error_without_mismatch_is_skipped_with_its_margin",),
        "the joint-speed assumption is labelled proved",
    ),
)


def _dirty(files: set[str]) -> list[str]:
    out = subprocess.run(
        ["git", "status", "--porcelain", "--", *sorted(files)], cwd=ROOT, capture_output=True,
        text=True, check=True,
    ).stdout
    return [line[3:] for line in out.splitlines() if line.strip()]


def run_mutant(mutant: Mutant, timeout_s: float) -> dict:
    path = ROOT / mutant.file
    original = path.read_bytes()
    text = original.decode("utf-8")
    count = text.count(mutant.original)
    if count != 1:
        return {"name": mutant.name, "outcome": "stale", "detail": f"snippet found {count}x"}
    started = time.perf_counter()
    try:
        path.write_text(text.replace(mutant.original, mutant.mutated), encoding="utf-8")
        try:
            run = subprocess.run(
                [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                 *mutant.tests],
                cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
            )  # fmt: skip
            outcome = "survived" if run.returncode == 0 else "killed"
            tail = (run.stdout.strip().splitlines() or [""])[-1]
        except subprocess.TimeoutExpired:
            outcome, tail = "timeout", f"tests ran over {timeout_s:g} s"
    finally:
        path.write_bytes(original)
    return {"name": mutant.name, "outcome": outcome, "detail": tail,
            "seconds": round(time.perf_counter() - started, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-k", default="", help="only mutants whose name contains this")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--timeout", type=float, default=900.0, help="per mutant, seconds")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if args.k in m.name]
    if args.list:
        for m in chosen:
            print(f"{m.name:32s} {m.file:28s} {m.what}")
        return 0
    dirty = _dirty({m.file for m in chosen})
    if dirty:
        print(f"mutants: refusing to mutate files with uncommitted changes: {dirty}",
              file=sys.stderr)
        return 2
    started = time.perf_counter()
    results = []
    for mutant in chosen:
        result = run_mutant(mutant, args.timeout)
        results.append(result)
        print(f"{result['outcome']:9s} {mutant.name:32s} {result.get('seconds', 0):6.1f} s  "
              f"{mutant.what}", flush=True)
    total = time.perf_counter() - started
    killed = sum(r["outcome"] == "killed" for r in results)
    print(f"{killed} of {len(results)} mutants killed in {total:.0f} s")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(
            {"results": results, "killed": killed, "total": len(results),
             "seconds": round(total, 1)}, indent=2) + "\n", encoding="utf-8")
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
