"""Figure code reads only stored data: it must not import the numerical core."""

import ast
from pathlib import Path

import pipeline.figures

CORE = ("pipeline.optics", "pipeline.basis", "pipeline.reconstruct", "pipeline.atmosphere", "pipeline.noise",
        "pipeline.fft", "studies")


def test_figure_modules_import_no_core_module():
    folder = Path(pipeline.figures.__file__).parent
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
