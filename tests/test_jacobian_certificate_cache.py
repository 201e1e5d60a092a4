"""Stored branch-and-bound partitions of the Jacobian bounds: a later process replays the
partition and recomputes every bound on it instead of searching.

References: the fresh search of the same process (its bound, its own final boxes), dense
sampling (a lower estimate every proved bound must dominate), and the joint box's volume and
random points in it (coverage of a replayed partition). Every test has its own cache
directory (``QVERIFY_CACHE_DIR`` set to a temporary directory).
"""

from __future__ import annotations

import base64
import json
import math
import zlib
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import jacobian_bounds as jb

from qverify.arms import load_arm

ROUNDOFF = 1e-12


@pytest.fixture(autouse=True)
def _cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    directory = tmp_path / "cache"
    monkeypatch.setenv("QVERIFY_CACHE_DIR", str(directory))
    return directory


def _certify(chain, **kwargs) -> jb.JacobianCertificate:
    return jb.certify_jacobian_bounds(chain, use_cache=False, **kwargs)


def _stored(chain) -> tuple[Path, dict]:
    path = jb.partition_cache_path(chain)
    assert path is not None and path.is_file()
    return path, json.loads(path.read_text())


def _codes(record: dict) -> np.ndarray:
    return np.frombuffer(zlib.decompress(base64.b64decode(record["partition"])), np.uint8)


def _with_codes(record: dict, codes: np.ndarray) -> dict:
    encoded = base64.b64encode(zlib.compress(np.asarray(codes, np.uint8).tobytes())).decode()
    return {**record, "partition": encoded}


def _write(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data))


@pytest.fixture(scope="module")
def puma_fresh(tmp_path_factory: pytest.TempPathFactory) -> jb.JacobianCertificate:
    """The PUMA's bounds by a search that stores nothing (the reference)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("QVERIFY_CACHE_DIR", str(tmp_path_factory.mktemp("unused")))
        return jb.certify_jacobian_bounds(load_arm("puma560"), use_cache=False,
                                          stored_partitions=False)


@pytest.mark.parametrize("name", ["puma560", "ur5e"])
def test_replayed_partition_proves_the_fresh_search_bound(name):
    chain = load_arm(name)
    first = _certify(chain)  # empty cache: a search, and the partition is stored
    assert first.kJp.source == first.kJo.source == "search"
    path, data = _stored(chain)
    assert data["norms"]["kJp"]["method"] == "branch_and_bound"
    again = _certify(chain)
    for fresh, replayed in ((first.kJp, again.kJp), (first.kJo, again.kJo)):
        assert replayed.source == "stored_partition"
        assert replayed.method == fresh.method
        assert math.isclose(replayed.bound, fresh.bound, rel_tol=ROUNDOFF, abs_tol=0.0)
        assert math.isclose(replayed.lower, fresh.lower, rel_tol=ROUNDOFF, abs_tol=0.0)
        assert replayed.interval_confirmed and fresh.interval_confirmed
        assert replayed.interval_leaves_total == fresh.interval_leaves_total
    # The replayed boxes are the search's own final boxes, bit for bit.
    problem = jb._position_problem(chain)
    outcome = jb._search_norm(problem, jb.DEFAULT_TOLERANCE, jb.DEFAULT_MAX_EVALUATIONS,
                              (jb._lever_bound(chain), "lever", jb._interval_lever_bound(chain)))
    lower, upper = jb._partition_leaves(problem, _codes(data["norms"]["kJp"]), 10**7)

    def rows(a, b):
        return sorted(map(tuple, np.concatenate([a, b], axis=1).tolist()))

    assert rows(lower, upper) == rows(*outcome.leaves)


def test_a_stored_bound_is_recomputed_not_read(puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    data["norms"]["kJp"]["bound"] *= 1.5  # looser: the replay still proves the true figure
    _write(path, data)
    again = _certify(chain)
    assert again.kJp.source == "stored_partition"
    assert math.isclose(again.kJp.bound, puma_fresh.kJp.bound, rel_tol=ROUNDOFF)


def test_a_stored_bound_edited_smaller_makes_a_fresh_search(puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    data["norms"]["kJp"]["bound"] *= 0.9
    _write(path, data)
    again = _certify(chain)
    assert again.kJp.source == "search"
    assert again.kJp.bound == puma_fresh.kJp.bound
    # ... and the file now holds the searched figure again.
    assert math.isclose(_stored(chain)[1]["norms"]["kJp"]["bound"], puma_fresh.kJp.bound,
                        rel_tol=ROUNDOFF)
    assert _certify(chain).kJp.source == "stored_partition"


def _tamper_cases(codes: np.ndarray) -> dict[str, np.ndarray]:
    last_split = int(np.flatnonzero(codes > 0)[-1])
    first_split = int(np.flatnonzero(codes > 0)[0])
    collapsed = codes.copy()
    collapsed[first_split] = 0  # a split turned into a leaf: its subtree's codes are now extra
    return {
        "missing last leaf": codes[:-1],
        "missing a leaf in the middle": np.delete(codes, codes.size // 2),
        "an extra code": np.append(codes, 0),
        "split into no variable": np.where(np.arange(codes.size) == last_split, 200, codes),
        "a split made a leaf": collapsed,
        "empty": codes[:0],
    }


@pytest.mark.parametrize(
    "case",
    ["missing last leaf", "missing a leaf in the middle", "an extra code",
     "split into no variable", "a split made a leaf", "empty"],
)
def test_a_tampered_partition_never_proves_less_than_a_search(case, puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    record = data["norms"]["kJp"]
    data["norms"]["kJp"] = _with_codes(record, _tamper_cases(_codes(record))[case])
    _write(path, data)
    again = _certify(chain)
    assert again.kJp.bound >= puma_fresh.kJp.bound * (1 - ROUNDOFF)
    assert again.kJp.interval_confirmed
    if again.kJp.source == "search":
        assert again.kJp.bound == puma_fresh.kJp.bound


def test_random_code_corruption_never_proves_less_than_a_search(puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    record = data["norms"]["kJp"]
    rng = np.random.default_rng(19)
    for _ in range(4):
        codes = _codes(record).copy()
        where = rng.integers(0, codes.size, size=3)
        codes[where] = rng.integers(0, 4, size=3)
        data["norms"]["kJp"] = _with_codes(record, codes)
        _write(path, data)
        again = _certify(chain)
        assert again.kJp.bound >= puma_fresh.kJp.bound * (1 - ROUNDOFF)


def test_a_finer_stored_partition_is_replayed_and_stays_sound(puma_fresh):
    """Splitting every last-generation leaf once more gives another valid partition: its
    replay is accepted, proves no more than the search (finer boxes, tighter vertex bounds),
    and still dominates dense sampling."""
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    record = data["norms"]["kJp"]
    codes = _codes(record).copy()
    problem = jb._position_problem(chain)
    lower, _ = jb._initial_boxes(problem)
    live, position = lower.shape[0], 0
    while position + live < codes.size:  # find the last generation
        generation = codes[position : position + live]
        position += live
        live = 2 * int(np.count_nonzero(generation))
    assert position + live == codes.size and not codes[position:].any()
    codes[position:] = 1  # split each of them in variable 0 ...
    finer = np.concatenate([codes, np.zeros(2 * live, np.uint8)])  # ... into two leaves
    data["norms"]["kJp"] = _with_codes(record, finer)
    _write(path, data)
    again = _certify(chain)
    assert again.kJp.source == "stored_partition"
    assert again.kJp.boxes == puma_fresh.kJp.interval_leaves_total + live
    assert again.kJp.bound <= puma_fresh.kJp.bound * (1 + ROUNDOFF)
    sampled, _ = jb.sampled_jacobian_norms(chain, samples=4000)
    assert again.kJp.bound >= sampled


@pytest.mark.parametrize("damage", ["truncated", "not json", "wrong types", "another key"])
def test_a_damaged_file_makes_a_fresh_search(damage, puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    path, data = _stored(chain)
    if damage == "truncated":
        text = path.read_text()
        path.write_text(text[: len(text) // 2])
    elif damage == "not json":
        path.write_bytes(b"\x00\xff" * 64)
    elif damage == "wrong types":
        data["norms"]["kJp"]["partition"] = 5
        data["norms"]["kJo"]["point"] = "x"
        data["norms"]["kJo"]["method"] = ["lever"]
        _write(path, data)
    else:  # the UR5e's partition under the PUMA's name
        ur5e = load_arm("ur5e")
        _certify(ur5e)
        path.write_text(_stored(ur5e)[0].read_text())
    again = _certify(chain)
    assert again.kJp.source == "search"
    assert again.kJp.bound == puma_fresh.kJp.bound
    assert again.kJo.bound == puma_fresh.kJo.bound


def test_an_unwritable_cache_directory_only_stores_nothing(tmp_path, monkeypatch, puma_fresh):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("QVERIFY_CACHE_DIR", str(blocker / "cache"))
    chain = load_arm("puma560")
    for _ in range(2):
        certificate = _certify(chain)
        assert certificate.kJp.source == "search"
        assert certificate.kJp.bound == puma_fresh.kJp.bound
    assert blocker.read_text() == "not a directory"


def test_the_file_is_keyed_by_tolerance_and_limits(puma_fresh):
    chain = load_arm("puma560")
    _certify(chain)
    paths = {
        jb.partition_cache_path(chain),
        jb.partition_cache_path(chain, 0.03),
        jb.partition_cache_path(chain, max_evaluations=10**6),
        jb.partition_cache_path(chain, within_limits=False),
    }
    assert len(paths) == 4
    other = _certify(chain, tolerance=0.03)
    assert other.kJp.source == "search"
    assert _certify(chain).kJp.source == "stored_partition"


def test_cache_directory_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("QVERIFY_CACHE_DIR", str(tmp_path / "explicit"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jb.partition_cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("QVERIFY_CACHE_DIR")
    assert jb.partition_cache_dir() == tmp_path / "xdg" / "qverify"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert jb.partition_cache_dir() == tmp_path / "home" / ".cache" / "qverify"


def test_any_code_sequence_that_replays_covers_the_box():
    """Random bisection trees: the replayed leaves fill the joint box (their volumes add up
    to its volume) and every random point of the box lies in a leaf."""
    chain = load_arm("ur5e")
    problem = jb._position_problem(chain)
    variables = problem.variables
    box_lower, box_upper = problem.lower[variables], problem.upper[variables]
    rng = np.random.default_rng(7)
    for _ in range(5):
        live = jb._initial_boxes(problem)[0].shape[0]
        codes = []
        for _generation in range(6):
            code = np.where(rng.random(live) < 0.6, rng.integers(1, variables.size + 1, live), 0)
            codes.append(code)
            live = 2 * int(np.count_nonzero(code))
        codes.append(np.zeros(live, dtype=int))
        lower, upper = jb._partition_leaves(problem, np.concatenate(codes).astype(np.uint8),
                                            10**6)
        volume = float(np.sum(np.prod(upper - lower, axis=1)))
        assert math.isclose(volume, float(np.prod(box_upper - box_lower)), rel_tol=1e-12)
        points = rng.uniform(box_lower, box_upper, size=(2000, variables.size))
        inside = np.all((points[:, None] >= lower) & (points[:, None] <= upper), axis=2)
        assert inside.any(axis=1).all()
        # Open interiors do not overlap: a generic point lies in exactly one leaf.
        assert (inside.sum(axis=1) == 1).all()


def test_replay_refuses_codes_that_do_not_close_the_tree():
    """Coverage is not taken from the file: codes that end while boxes are open, that run on
    after the tree is closed, or that grow past the budget are refused."""
    chain = load_arm("puma560")
    _certify(chain)
    codes = _codes(_stored(chain)[1]["norms"]["kJp"])
    problem = jb._position_problem(chain)
    leaves = jb._partition_leaves(problem, codes, 10**6)[0].shape[0]
    for cut in (0, 1, codes.size // 3, codes.size - 1):
        with pytest.raises(jb._StoredPartitionError, match="ends while boxes"):
            jb._partition_leaves(problem, codes[:cut], 10**6)
    with pytest.raises(jb._StoredPartitionError, match="left over"):
        jb._partition_leaves(problem, np.append(codes, 0), 10**6)
    with pytest.raises(jb._StoredPartitionError, match="larger than the search budget"):
        jb._partition_leaves(problem, codes, leaves - 1)
    assert jb._partition_leaves(problem, codes, leaves)[0].shape[0] == leaves
