"""The README's API example runs as printed and prints the counts it claims."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_api_example_counts(capsys):
    text = README.read_text()
    block = re.search(r"## The API\n\n```python\n(.*?)```", text, re.S).group(1)
    exec(compile(block, "README.md", "exec"), {})
    printed = capsys.readouterr().out.split()
    # 64x64 = 4096 pixels, 2016 of them hidden behind the triangle (llvmpipe's count).
    assert printed == ["2080", "2080"]


def test_readme_quick_start_has_two_commands():
    text = README.read_text()
    block = re.search(r"## Quick start\n\n```sh\n(.*?)```", text, re.S).group(1)
    lines = [ln for ln in block.splitlines() if ln.strip()]
    assert len(lines) == 2
    ci = (README.parent / ".ci" / "run").read_text()
    assert lines[1] in ci  # CI runs the test command verbatim
