"""Shared fixtures: seeded generators and random unit quaternions."""

from __future__ import annotations

import os

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def _private_cache_dir(tmp_path_factory):
    """Stored Jacobian-bound partitions go to one directory of this test run (shared by the
    xdist workers and the CLI subprocesses; writes are atomic), not the user's cache."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the run's root, above each worker's own directory
    previous = os.environ.get("QVERIFY_CACHE_DIR")
    os.environ["QVERIFY_CACHE_DIR"] = str(root / "qverify-cache")
    yield
    if previous is None:
        os.environ.pop("QVERIFY_CACHE_DIR", None)
    else:
        os.environ["QVERIFY_CACHE_DIR"] = previous


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20080101)


def random_quaternions(rng: np.random.Generator, count: int) -> np.ndarray:
    """Uniform random unit quaternions (wxyz), shape (count, 4)."""
    raw = rng.normal(size=(count, 4))
    return raw / np.linalg.norm(raw, axis=1, keepdims=True)


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    """Double-cover-aware equality: a == b or a == -b, row by row."""
    a, b = np.asarray(a), np.asarray(b)
    direct = np.max(np.abs(a - b), axis=-1)
    flipped = np.max(np.abs(a + b), axis=-1)
    return bool(np.all(np.minimum(direct, flipped) < atol))


# ------------------------------------------------------------------ headless Chromium
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-logging=stderr",
    "--v=0",
)


def chromium_or_skip() -> str:
    """The browser's path; on CI a missing one fails (``.ci/run`` installs it)."""
    import os
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    if os.environ.get("CI"):
        pytest.fail("chromium is not installed; .ci/run installs Debian's chromium")
    pytest.skip("chromium is not installed here (.ci/run installs it on CI)")


def chromium_dom(page, profile) -> tuple[str, list[str]]:
    """Load ``page`` (a path) offline in headless Chromium: ``(DOM after scripts ran,
    console lines)``; the load itself must succeed."""
    import subprocess

    browser = chromium_or_skip()
    dom = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--dump-dom", page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    return dom.stdout, [line for line in dom.stderr.splitlines() if "CONSOLE" in line]
