"""The README's Python examples run as written (documentation that cannot rot silently)."""

from __future__ import annotations

import pathlib
import re


def test_readme_python_blocks_run():
    text = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 3
    namespace: dict = {}
    exec(compile("\n".join(blocks), "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["report"].verdict.value == "pass"
    assert namespace["result"].eta_err[-1] > 0.999
    assert namespace["gate"].verdict.value == "pass"  # the notebook session
