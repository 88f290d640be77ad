"""docs/python-api.md's examples run as written, so that the page cannot rot.

The example (a smoke-scale study run from Python, then its store opened with xarray) is taken from the page
itself, written to a file in a temporary folder and run there in a fresh interpreter, as a reader would run it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "python-api.md"

pytestmark = pytest.mark.slow


def first_python_block(text: str) -> str:
    """The first fenced ```python block of a Markdown page."""
    m = re.search(r"^```python\n(.*?)^```", text, re.S | re.M)
    assert m, f"{PAGE}: no ```python block"
    return m.group(1)


def test_first_example_runs(tmp_path):
    code = first_python_block(PAGE.read_text(encoding="utf-8"))
    assert "studies.run(" in code and "open_zarr(" in code, "the first example runs a study and opens its store"
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "TMPDIR": str(tmp_path)}          # the example's tempfile.mkdtemp() lands here
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "D_over_r0" in res.stdout, res.stdout[-2000:]     # the printed variable, indexed by D/r0
    assert list(tmp_path.glob("*/convergence/data.zarr")), "the store was written where the example said"


@pytest.mark.parametrize("heading, call, module", [
    ("## Your HCIpy pyramid", "from_hcipy(", "hcipy"),
    ("## Your HCIpy Zernike WFS", "from_hcipy(", "hcipy"),
    ("## Your OOPAO pyramid", "from_oopao(", "OOPAO"),
])
def test_the_simulator_examples_run(tmp_path, heading, call, module):
    """docs/python-api.md's bridges, as written, in at most 10 lines besides the imports: the simulator's frame
    reconstructed and certified, not flagged."""
    pytest.importorskip(module)
    text = PAGE.read_text(encoding="utf-8")
    code = first_python_block(text[text.index(heading):])
    body = [ln for ln in code.splitlines() if ln.strip() and not ln.startswith(("import ", "from ", " "))]
    assert call in code and len(body) <= 10, body
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    score, flagged = res.stdout.strip().splitlines()[-1].split("] [")
    assert 0.5 < float(score.strip("[] \n")) < 1.5 and flagged.strip("[] \n") == "False", res.stdout[-2000:]
