"""The Python examples in README.md run as written (the MPC script is examples/quickstart_mpc.py)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
QUICKSTART = (ROOT / "examples" / "quickstart_mpc.py").read_text().split('"""', 2)[2].lstrip("\n")


def test_readme_shows_the_quickstart_script_verbatim():
    # tests/test_mpc_quickstart.py runs the script and checks what it claims
    assert QUICKSTART in BLOCKS


@pytest.mark.parametrize("index", [i for i, block in enumerate(BLOCKS) if block != QUICKSTART])
def test_readme_example_runs(index):
    exec(compile(BLOCKS[index], f"README.md[python block {index}]", "exec"), {"__name__": "__readme__"})
