"""The README's Python example runs as written (it loads the shipped guardian)."""

import re
from pathlib import Path

import pytest

from guardian_policy.policies import available_pretrained

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.skipif("canyon_cfc" not in available_pretrained(), reason="canyon_cfc is not shipped")
def test_readme_python_example_runs(capsys):
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.S)
    assert block is not None, "README.md has no python example"
    exec(compile(block.group(1), "README.md", "exec"), {})
    intervention, action = capsys.readouterr().out.strip().splitlines()[-1].split(" ", 1)
    assert 0.0 <= float(intervention) <= 1.0 and "[" in action
