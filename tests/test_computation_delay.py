"""requirements.computation_delay: the sampled arm loop with its delay judged by sampled_data,
and a rate that passes without the delay and fails with one sample confirmed by Drake."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from qverify.proofs.status import Status

from qverify.config import ConfigError, parse_config
from qverify.gate import run_gate
from qverify.linearize import lowest_stable_rate

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"


def _config(rate: float, delay: str | None, runs: int = 1):
    text = (EXAMPLES / "puma560_rmrc.yaml").read_text(encoding="utf-8")
    text = text.replace("control_rate_hz: 1000", f"control_rate_hz: {rate}")
    if delay is not None:
        text = text.replace(
            "  settle_time_s: 4.5", f"  settle_time_s: 4.5\n  computation_delay: {delay}"
        )
    text += f"simulation: {{runs: {runs}}}\n"
    return parse_config(text, "examples/puma560_rmrc.yaml", EXAMPLES)


def test_delay_is_read_in_samples_or_seconds_rounded_up():
    assert _config(1000, "{samples: 2}").requirements.computation_delay_samples == 2
    assert _config(1000, "{seconds: 0.0015}").requirements.computation_delay_samples == 2
    assert _config(1000, None).requirements.computation_delay_samples == 0
    with pytest.raises(ConfigError, match="exactly one of"):
        _config(1000, "{samples: 1, seconds: 0.001}")
    with pytest.raises(ConfigError, match="whole number of samples"):
        _config(1000, "{samples: 1.5}")


def test_sampled_data_judges_the_delayed_arm_loop_and_says_how_the_rate_moved():
    config = _config(1000, "{samples: 1}")
    result = run_gate(config, simulate=False, falsify=False, empirical_samples=0)
    check = next(c for c in result.checks if c.id == "sampled_data")
    assert check.status is Status.PASS
    expected = lowest_stable_rate(config.chain, _gains(config), config.start_q, delay_samples=1)
    assert check.details["lowest_stable_rate_hz"] == pytest.approx(expected, rel=1e-9)
    assert check.details["lowest_stable_rate_hz"] > check.details["lowest_stable_rate_hz_undelayed"]
    assert "moves the lowest stable rate from" in check.reason


def _gains(config):
    from qverify.gains import build_gains

    return build_gains(config.controller, config.task, config.gains, config.chain.dof)


def test_a_rate_that_passes_without_delay_fails_with_one_sample_and_drake_agrees():
    probe = _config(1000, "{samples: 1}")
    gains = _gains(probe)
    without = lowest_stable_rate(probe.chain, gains, probe.start_q, delay_samples=0)
    with_one = lowest_stable_rate(probe.chain, gains, probe.start_q, delay_samples=1)
    rate = float(np.sqrt(without * with_one))  # between the two
    plain = run_gate(_config(rate, None), simulate=False, falsify=False, empirical_samples=0)
    assert next(c for c in plain.checks if c.id == "sampled_data").status is Status.PASS
    delayed = run_gate(_config(rate, "{samples: 1}"), falsify=False, empirical_samples=0)
    by_id = {c.id: c for c in delayed.checks}
    assert by_id["sampled_data"].status is Status.FAIL
    # The Drake run with the torque applied one period late does not settle.
    assert by_id["simulation"].status is Status.FAIL, by_id["simulation"].reason
