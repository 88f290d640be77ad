"""Figure and report code reads only stored data: it must not import the numerical core.

The report reads the studies' declarations (their order, paper targets and claims: ``studies.REGISTRY``), not
their computations; ``tests/test_layering.py`` holds the whole set of layering rules.
"""

import ast
from pathlib import Path

import pytest

import pipeline.figures
import pipeline.report

CORE = ("pipeline.optics", "pipeline.basis", "pipeline.reconstruct", "pipeline.atmosphere", "pipeline.noise",
        "pipeline.fft", "pipeline.bench", "pipeline.control", "pipeline.system", "pipeline.timers")


@pytest.mark.parametrize("package", [pipeline.figures, pipeline.report], ids=["figures", "report"])
def test_figure_and_report_modules_import_no_core_module(package):
    folder = Path(package.__file__).parent
    files = sorted(folder.glob("*.py"))
    assert len(files) >= 2
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for n in names:
                assert not n.startswith(CORE), f"{f.name} imports {n}"
