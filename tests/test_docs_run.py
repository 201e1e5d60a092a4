"""Every code block of README.md and docs/*.md is run by the suite, or says why not.

A block's kind is its fence's language:

- ``python``: runs. The blocks of README.md and docs/drake_api.md run in
  tests/test_readme.py and tests/test_drake_api.py (which check what they compute); here, each
  of those tests is held to read every python block of its file (a block fenced some other
  way, ```` ```py ```` or indented, would be missed there and fails here).
- ``sh``: every line is a ``qverify`` command (``\\`` continuations joined), run by bash in a
  scratch folder that holds ``examples/``; it must exit 0, 1 or 3 (a verdict) without an
  internal error. A command too long for the suite runs in a short form given in a comment
  ``<!-- docs-test: run: ... -->`` just before the fence, one command a line, which must keep
  every option of the command it stands for (only the values may shrink).
- ``yaml``: parses; a gains.yaml (``arm`` and ``controller`` keys) validates; a CI step's
  ``qverify`` command (``run:``, ``script:``) parses with qverify's own argument parser.
- ``json``: parses.
- anything else (output samples, equations, ``text``) and a shell line that is not
  ``qverify``: needs ``<!-- docs-test: illustrative: REASON -->`` just before the fence, with a
  reason of three words or more.

README.md and docs/drake_api.md belong to other owners: the directives they do not carry yet
are in :data:`PENDING_DIRECTIVES`, keyed by the file and the block's first line (a directive in
the file wins); each is to move into its file.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PYTHON_TESTS = {"README.md": "tests/test_readme.py", "drake_api.md": "tests/test_drake_api.py"}
"""The files whose python blocks another test runs, and that test."""
VERDICT_CODES = (0, 1, 3)
"""Exit codes of a command that ran: pass, a check fails, inconclusive."""

PENDING_DIRECTIVES = {
    ("drake_api.md", "PlantMismatchError: end_effector_frame 'link6' (chain tool 'tool0'): the "
     "chain disagrees with"): "illustrative: a sample error message; tests/test_drake_api.py "
    "raises it and matches its text",
}
"""Directives for other owners' blocks until their files carry them (module docstring)."""


@dataclass
class Block:
    file: Path
    line: int  # the fence's line, 1-based
    language: str
    text: str
    directive: str | None

    @property
    def where(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"


FENCE = re.compile(r"^(?P<indent> *)(?P<fence>```+|~~~+)(?P<info>[^\n`]*)$")
DIRECTIVE = re.compile(r"<!--\s*docs-test:\s*(?P<body>.*?)\s*-->\s*$", re.S)


def blocks_of(path: Path) -> list[Block]:
    """The fenced blocks of ``path`` (CommonMark fences, any indent), each with the
    ``docs-test`` directive of the comment that ends on the line before it."""
    lines = path.read_text(encoding="utf-8").splitlines()
    found, index = [], 0
    while index < len(lines):
        match = FENCE.match(lines[index])
        if not match:
            index += 1
            continue
        indent, fence = match.group("indent"), match.group("fence")
        start = index
        index += 1
        body = []
        while index < len(lines) and not re.match(
            rf"^ *{re.escape(fence[0])}{{{len(fence)},}}\s*$", lines[index]
        ):
            body.append(lines[index][len(indent):] if lines[index].startswith(indent) else
                        lines[index].lstrip())  # fmt: skip
            index += 1
        assert index < len(lines), f"{path.name}:{start + 1}: a fence that is never closed"
        index += 1
        directive = None
        if start > 0 and lines[start - 1].strip().endswith("-->"):  # touches the fence
            before = "\n".join(lines[max(0, start - 12) : start])
            comment = DIRECTIVE.match(before[before.rfind("<!--") :])
            if comment:
                directive = comment.group("body")
        text = "\n".join(body) + "\n"
        language = match.group("info").strip().split(" ")[0].lower()
        if directive is None:
            directive = PENDING_DIRECTIVES.get((path.name, body[0] if body else ""))
        found.append(Block(path, start + 1, language, text, directive))
    return found


ALL_BLOCKS = [block for path in DOCS for block in blocks_of(path)]


def _illustrative_reason(block: Block) -> str | None:
    if block.directive and block.directive.startswith("illustrative:"):
        return block.directive.removeprefix("illustrative:").strip()
    return None


def _shell_lines(text: str) -> list[str]:
    """The logical lines of a shell block, continuations joined, comments and blanks out."""
    joined = re.sub(r"\\\n\s*", " ", text)
    lines = []
    for line in joined.splitlines():
        code = line.split(" #")[0].strip() if not line.lstrip().startswith("#") else ""
        if code:
            lines.append(code)
    return lines


def _options(command: str) -> set[str]:
    return {token.split("=")[0] for token in shlex.split(command) if token.startswith("-")}


def _subcommand(command: str) -> tuple[str, ...]:
    tokens = [t for t in shlex.split(command) if not t.startswith("-")]
    return tuple(tokens[:2])  # ("qverify", "<subcommand>")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A folder with ``examples/`` (linked) and an empty ``build/``, for relative paths."""
    folder = tmp_path_factory.mktemp("docs")
    (folder / "examples").symlink_to(ROOT / "examples")
    (folder / "build").mkdir()
    return folder


def _run_qverify(command: str, folder: Path) -> None:
    environment = dict(os.environ)
    environment["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{environment['PATH']}"
    environment.pop("GITHUB_ACTIONS", None)
    result = subprocess.run(
        ["bash", "-c", command], cwd=folder, capture_output=True, text=True, timeout=300,
        env=environment,
    )  # fmt: skip
    assert result.returncode in VERDICT_CODES, (command, result.returncode, result.stderr[-2000:])
    assert "internal error" not in result.stderr and "Traceback" not in result.stderr, command


def test_the_blocks_are_found():
    """The parser sees the blocks a reader sees (a count that only grows as docs are added)."""
    by_file = {}
    for block in ALL_BLOCKS:
        by_file.setdefault(block.file.name, []).append(block)
    assert len(by_file["README.md"]) >= 10
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        fences = sum(1 for line in text.splitlines() if FENCE.match(line))
        assert fences == 2 * len(by_file.get(path.name, [])), path.name


def test_every_block_is_run_or_says_why_not():
    """No block is left without a way to run it or a stated reason."""
    runnable = {"python", "sh", "yaml", "json"}
    problems = []
    for block in ALL_BLOCKS:
        reason = _illustrative_reason(block)
        if block.directive is not None and reason is None and not block.directive.startswith(
            "run:"
        ):
            problems.append(f"{block.where}: unknown directive {block.directive!r}")
        if reason is not None:
            if len(reason.split()) < 3:
                problems.append(f"{block.where}: an illustrative block needs a reason")
            continue
        if block.language not in runnable:
            problems.append(
                f"{block.where}: a {block.language or 'plain'} block needs "
                "'<!-- docs-test: illustrative: REASON -->' before its fence"
            )
        if block.language == "sh" and not (block.directive or "").startswith("run:"):
            for line in _shell_lines(block.text):
                if not line.startswith("qverify"):
                    problems.append(f"{block.where}: {line!r} is not a qverify command")
    assert not problems, "\n".join(problems)


def test_python_blocks_are_each_run_by_their_test():
    for block in ALL_BLOCKS:
        if block.language in ("python", "py", "pycon", "python3"):
            assert block.file.name in PYTHON_TESTS, f"{block.where}: no test runs it"
    for name, test in PYTHON_TESTS.items():
        path = ROOT / ("README.md" if name == "README.md" else f"docs/{name}")
        source = (ROOT / test).read_text(encoding="utf-8")
        assert name in source and r'```python\n(.*?)```' in source, test
        theirs = re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)
        ours = [b.text for b in ALL_BLOCKS if b.file == path and b.language == "python"]
        assert [t.strip() for t in theirs] == [t.strip() for t in ours], name


SHELL_BLOCKS = [
    b for b in ALL_BLOCKS if b.language == "sh" and _illustrative_reason(b) is None
]


@pytest.mark.parametrize("block", SHELL_BLOCKS, ids=[b.where for b in SHELL_BLOCKS])
def test_shell_blocks_run(block, scratch):
    written = [line for line in _shell_lines(block.text) if line.startswith("qverify")]
    if (block.directive or "").startswith("run:"):
        short = [c.strip() for c in block.directive.removeprefix("run:").splitlines() if c.strip()]
        assert short, f"{block.where}: an empty run directive"
        for command in written:  # each written command has a short form keeping its options
            same = [s for s in short if _subcommand(s) == _subcommand(command)]
            assert same, f"{block.where}: no short form of {command!r}"
            assert any(_options(command) <= _options(s) for s in same), (block.where, command)
        commands = short
    else:
        commands = written
    assert commands, block.where
    for command in commands:
        _run_qverify(command, scratch)


YAML_BLOCKS = [b for b in ALL_BLOCKS if b.language == "yaml" and _illustrative_reason(b) is None]


@pytest.mark.parametrize("block", YAML_BLOCKS, ids=[b.where for b in YAML_BLOCKS])
def test_yaml_blocks_parse_and_their_qverify_commands_are_valid(block):
    from qverify.cli import build_parser
    from qverify.config import parse_config

    document = yaml.safe_load(block.text)
    if isinstance(document, dict) and {"arm", "controller"} <= set(document):
        parse_config(block.text, block.where, ROOT / "examples")

    commands = []

    def walk(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("run", "script", "entry") and isinstance(value, str):
                    commands.append(value)
                elif key == "script" and isinstance(value, list):
                    commands.extend(v for v in value if isinstance(v, str))
                else:
                    walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(document)
    parser = build_parser()
    for command in commands:
        tokens = shlex.split(command)
        if tokens and tokens[0] == "qverify":
            parser.parse_args(tokens[1:])  # exits (SystemExit) on an option qverify lacks


JSON_BLOCKS = [b for b in ALL_BLOCKS if b.language == "json"]


@pytest.mark.parametrize("block", JSON_BLOCKS, ids=[b.where for b in JSON_BLOCKS])
def test_json_blocks_parse(block):
    json.loads(block.text)


def test_every_library_the_package_imports_is_declared():
    """The README's install promise: pyproject.toml declares every third-party library that
    qverify's code imports (matplotlib, for the report's figures, once arrived only through
    python-control), and requirements.lock pins each."""
    import ast
    import tomllib
    from importlib.metadata import packages_distributions

    imported = set()
    for folder in ("qverify", "systems", "proofs", "reports"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    imported |= {alias.name.split(".")[0] for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    imported.add(node.module.split(".")[0])
    third_party = {m for m in imported if m not in sys.stdlib_module_names and m != "qverify"}
    assert "matplotlib" in third_party
    distributions = packages_distributions()

    def name(requirement: str) -> str:
        return re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0].lower().replace("_", "-")

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    declared = {name(r) for r in project["project"]["dependencies"]}
    pinned = {
        name(line) for line in (ROOT / "requirements.lock").read_text().splitlines()
        if "==" in line and not line.startswith("#")
    }  # fmt: skip
    for module in sorted(third_party):
        owners = {d.lower().replace("_", "-") for d in distributions.get(module, [])}
        assert owners, f"{module}: imported but not installed"
        assert owners & declared, f"{module} ({sorted(owners)}) is not in pyproject's dependencies"
        assert owners & pinned, f"{module} ({sorted(owners)}) is not pinned in requirements.lock"
