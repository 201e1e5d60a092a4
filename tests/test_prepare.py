"""``qverify prepare`` and the first-run notice: the kernel cache's state is read from the
files numba writes, and the CLI says when a run is about to compile."""

from __future__ import annotations

import sys

import pytest

import qverify.kernels.prepare as prepare
from qverify.cli import main


def test_the_cache_is_cold_until_the_main_kernel_has_stored_code(tmp_path, monkeypatch):
    monkeypatch.setattr(prepare, "_cache_dir", lambda: tmp_path)
    assert prepare.cache_is_cold()
    (tmp_path / "control.controller_output_into-418.py311.nbi").write_bytes(b"")
    assert prepare.cache_is_cold()  # another kernel's code is not the falsification's
    (tmp_path / "integrate.rk4_batch-406.py27.nbi").write_bytes(b"")
    assert prepare.cache_is_cold()  # another Python's code is not this one's
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    (tmp_path / f"integrate.rk4_batch-406.{tag}.nbi").write_bytes(b"")
    assert not prepare.cache_is_cold()


def test_the_cold_test_looks_where_numba_stores_the_main_kernel():
    """The file name and folder cache_is_cold looks for are those numba itself uses for the
    falsification's kernel (its cache object's own index name and path)."""
    import fnmatch
    from pathlib import Path

    from qverify.kernels.integrate import rk4_batch

    cache = rk4_batch.kernel._cache
    assert Path(cache._cache_path) == prepare._cache_dir()
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    assert fnmatch.fnmatch(cache._cache_file._index_name, f"{prepare._MAIN_KERNEL}*.{tag}.nbi")


@pytest.mark.parametrize("cold", [True, False])
def test_a_check_says_it_compiles_only_when_the_cache_is_cold(cold, capsys, monkeypatch):
    monkeypatch.setattr(prepare, "cache_is_cold", lambda: cold)
    code = main(["check", "examples/rrr_position.yaml", "--no-sim", "--no-falsify",
                 "--samples", "0"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3, err  # inconclusive: the falsification was opted out of
    assert ("compiling the kernels (first run" in err) == cold
    assert ("qverify prepare" in err) == cold


def test_prepare_without_the_bundled_examples_is_a_clear_error(capsys, monkeypatch):
    monkeypatch.setattr(prepare, "_examples_dir", lambda: None)
    assert main(["prepare"]) == 2
    err = capsys.readouterr().err
    assert "qverify: error:" in err and "rrr_position.yaml" in err and "first check" in err


def test_prepare_compiles_through_the_gate_of_each_example(capsys, monkeypatch):
    """Each example is loaded and run through the gate with tiny budgets (the gate itself is
    replaced here: its real runs are what ``make`` pays at install)."""
    import qverify.gate

    seen = []

    def gate(config, **options):
        seen.append((config.arm_name, options))

    monkeypatch.setattr(qverify.gate, "run_gate", gate)
    assert main(["prepare"]) == 0
    err = capsys.readouterr().err
    assert "1 of 2" in err and "2 of 2" in err and "done in" in err
    assert [name for name, _ in seen] == ["urdf/rrr_position_arm.urdf", "puma560"]
    assert all(o["simulate"] and o["falsify_runs"] <= 8 for _, o in seen)
