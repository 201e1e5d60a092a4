"""Where the test suite's time goes: the gate evaluations and subprocesses each test makes.

As a pytest plugin it logs, per xdist worker, every in-process ``qverify.gate.run_gate`` call
(the document's file name, a digest of its parsed content, the options, seconds) and every
subprocess (argv, seconds until it was waited for), each with the test that made it::

    PYTHONPATH=benchmarks QVERIFY_SUITE_PROFILE=/tmp/suite-profile \\
        .venv/bin/python -m pytest -q -n 2 --dist loadfile --durations=0 -m "not slow" \\
        -p suite_profile > /tmp/suite-profile/pytest.log

Run as a script it summarises the logs: gate evaluations repeated on the same document and
options (what a shared result could save), subprocess time per test, and test time per file
(from the ``--durations=0`` log)::

    .venv/bin/python benchmarks/suite_profile.py /tmp/suite-profile

Times measured this way are the suite's own, under whatever else the machine runs: compare
shares within one run, not seconds across runs.
"""

from __future__ import annotations

import collections
import hashlib
import json
import os
import pathlib
import re
import subprocess
import sys
import time

_DIRECTORY = os.environ.get("QVERIFY_SUITE_PROFILE", "/tmp/suite-profile")
_running = {"test": None}
_log = None


def _write(record: dict) -> None:
    global _log
    if _log is None:
        pathlib.Path(_DIRECTORY).mkdir(parents=True, exist_ok=True)
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        _log = open(pathlib.Path(_DIRECTORY) / f"log-{worker}.jsonl", "a")  # noqa: SIM115
    _log.write(json.dumps(record) + "\n")
    _log.flush()


def _digest(document) -> str:
    text = json.dumps(document, sort_keys=True, default=repr)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


try:
    import pytest
except ImportError:  # the summariser needs no pytest
    pytest = None

if pytest is not None:

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_call(item):
        _running["test"] = item.nodeid
        yield

    def pytest_configure(config):
        import qverify.gate as gate

        real_gate = gate.run_gate

        def timed_gate(gate_config, **options):
            started = time.perf_counter()
            try:
                return real_gate(gate_config, **options)
            finally:
                _write({
                    "kind": "gate", "test": _running["test"],
                    "file": os.path.basename(str(gate_config.file)),
                    "document": _digest(gate_config.raw),
                    "options": {k: repr(v) for k, v in options.items() if k != "progress"},
                    "s": time.perf_counter() - started,
                })

        gate.run_gate = timed_gate
        real_init, real_wait = subprocess.Popen.__init__, subprocess.Popen.wait

        def init(self, args, *rest, **keywords):
            argv = args if isinstance(args, str) else [str(a) for a in args]
            self._suite_profile = (time.perf_counter(), argv, _running["test"])
            return real_init(self, args, *rest, **keywords)

        def wait(self, *rest, **keywords):
            code = real_wait(self, *rest, **keywords)
            started = getattr(self, "_suite_profile", None)
            if started is not None:
                del self._suite_profile
                _write({"kind": "process", "test": started[2], "argv": started[1],
                        "s": time.perf_counter() - started[0]})
            return code

        subprocess.Popen.__init__, subprocess.Popen.wait = init, wait


def summarise(directory: pathlib.Path, top: int = 15) -> None:
    records = [json.loads(line) for log in sorted(directory.glob("log-*.jsonl"))
               for line in log.read_text().splitlines()]
    gates = [r for r in records if r["kind"] == "gate"]
    processes = [r for r in records if r["kind"] == "process"]
    print(f"{len(gates)} gate evaluations, {sum(r['s'] for r in gates):.0f} s; "
          f"{len(processes)} subprocesses, {sum(r['s'] for r in processes):.0f} s")
    same = collections.defaultdict(list)
    for r in gates:
        same[(r["file"], r["document"], json.dumps(r["options"], sort_keys=True))].append(r)
    repeated = sorted(((k, v) for k, v in same.items() if len(v) > 1),
                      key=lambda kv: -sum(r["s"] for r in kv[1][1:]))
    print(f"\nrepeated evaluations (same document and options): "
          f"{sum(sum(r['s'] for r in v[1:]) for _, v in repeated):.0f} s beyond the first")
    for (name, _, options), runs in repeated[:top]:
        tests = sorted({(r["test"] or "?").split("::")[0] for r in runs})
        print(f"  {sum(r['s'] for r in runs[1:]):6.1f} s  {len(runs):3d}×  {name} {options} "
              f"{tests}")
    per_test = collections.Counter()
    for r in processes:
        per_test[(r["test"] or "(outside a test)").split("[")[0]] += r["s"]
    print("\nsubprocess seconds per test")
    for test, seconds in per_test.most_common(top):
        print(f"  {seconds:6.1f} s  {test}")
    log = directory / "pytest.log"
    if log.exists():
        per_file = collections.Counter()
        for line in log.read_text().splitlines():
            match = re.match(r"([\d.]+)s (call|setup|teardown)\s+(\S+?)::", line)
            if match:
                per_file[match.group(3)] += float(match.group(1))
        print(f"\ntest seconds per file ({sum(per_file.values()):.0f} s in all)")
        for name, seconds in per_file.most_common(top):
            print(f"  {seconds:6.1f} s  {name}")


if __name__ == "__main__":
    summarise(pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else _DIRECTORY))
