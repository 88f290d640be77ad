"""The package's layers, read from every module's imports (AST), and its import graph has no circle.

- the numerical core (arrays in, arrays out) imports nothing of the campaign,
  the studies, the report, the command line, the config, nor Hydra, OmegaConf,
  dask, xarray or zarr;
- the campaign engine imports neither the studies nor the core;
- figures, the report and the claims read stored data: they import no core module;
- a study's summary reads its stored Dataset: no engine, no study, no config;
- the bench and the closed-loop control are core: they import no campaign module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Modules of the numerical core (a package name covers its submodules).
CORE = ("pipeline.optics", "pipeline.reconstruct", "pipeline.basis", "pipeline.bench", "pipeline.control",
        "pipeline.atmosphere", "pipeline.noise", "pipeline.fft", "pipeline.kernels", "pipeline.system",
        "pipeline.timers", "pipeline.hcipy_import", "pipeline.rounding", "pipeline.interop")
CAMPAIGN = ("pipeline.campaign",)
READERS = ("pipeline.figures", "pipeline.report", "pipeline.claims")
#: A study's summary.json from its stored Dataset: it may use the core's pure functions on stored numbers.
SUMMARIES = ("pipeline.summaries",)
THIRD_PARTY_OFF_CORE = ("hydra", "omegaconf", "dask", "distributed", "xarray", "zarr")

#: (layer, imports it must not make, why)
RULES = [
    (CORE, CAMPAIGN + ("studies", "pipeline.report", "pipeline.figures", "pipeline.cli", "pipeline.config",
                       "pipeline.commands")
     + THIRD_PARTY_OFF_CORE,
     "the core is arrays in, arrays out"),
    (CAMPAIGN, ("studies",) + CORE, "the engine is generic: it knows no study and no physics"),
    (READERS, CORE, "figures and the report read stored data only"),
    (SUMMARIES, CAMPAIGN + ("studies", "pipeline.report", "pipeline.cli", "pipeline.config", "hydra", "omegaconf",
                            "dask", "distributed", "zarr"),
     "a summary reads a stored Dataset: no engine, no study, no config"),
]


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, root: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in it (inside functions too), as absolute names."""
    tree = ast.parse(path.read_text(), filename=str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)   # ``from pipeline import fft`` imports a module
    return out


def modules(root: Path) -> dict[str, Path]:
    return {module_name(p, root): p for top in ("pipeline", "studies") for p in sorted((root / top).rglob("*.py"))}


def violations(root: Path) -> list[str]:
    """``module imports name (why)`` for every import that breaks a rule."""
    found = []
    mods = modules(root)
    for name, path in mods.items():
        for layer, banned, why in RULES:
            if not _within(name, layer):
                continue
            for imp in sorted(imports(path, root)):
                if _within(imp, banned) and not _within(imp, layer):
                    found.append(f"{name} imports {imp} ({why})")
    return found


def package_of(name: str) -> str:
    """The package a module belongs to, for the package graph: ``pipeline.<pkg>`` (a module of ``pipeline``'s
    own, e.g. ``pipeline.claims``, is its own node), or ``studies``."""
    return "studies" if name.split(".")[0] == "studies" else ".".join(name.split(".")[:2])


def cycles(root: Path, packages: bool = False) -> list[list[str]]:
    """Circles in the graph of the package's own modules (every import, function-level ones too); with
    ``packages``, in the graph of the packages they belong to (:func:`package_of`)."""
    mods = modules(root)
    graph = {}
    for name, path in mods.items():
        deps = set()
        for imp in imports(path, root):
            # the longest known module the import names (``pipeline.optics.mask.FocalMask`` -> the module)
            parts = imp.split(".")
            for k in range(len(parts), 0, -1):
                cand = ".".join(parts[:k])
                if cand in mods and cand != name:
                    deps.add(cand)
                    break
        # a package's __init__ imported on the way to a submodule is not a dependency of note
        deps = {d for d in deps if not (mods[d].name == "__init__.py" and mods[d].stat().st_size < 400)}
        if packages:
            graph.setdefault(package_of(name), set()).update(package_of(d) for d in deps
                                                            if package_of(d) != package_of(name))
        else:
            graph[name] = deps
    found, state = [], {}

    def visit(n, stack):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                found.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [])
    return found


def test_the_layers_hold():
    bad = violations(ROOT)
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_circle():
    found = cycles(ROOT)
    assert not found, "\n".join(" -> ".join(c) for c in found)


def test_the_package_graph_has_no_circle():
    """No two packages import each other, even through different modules (the report reads the studies'
    registry; the studies judge claims with :mod:`pipeline.claims`, not the report's)."""
    found = cycles(ROOT, packages=True)
    assert not found, "\n".join(" -> ".join(c) for c in found)


def _copy_tree(tmp_path) -> None:
    """The package's modules (pipeline, studies) copied under ``tmp_path``, to plant a violation in."""
    for top in ("pipeline", "studies"):
        for p in (ROOT / top).rglob("*.py"):
            dest = tmp_path / p.relative_to(ROOT)
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_text(p.read_text())


@pytest.mark.parametrize("where, source, expected", [
    ("pipeline/optics/planted.py", "from pipeline.campaign.cache import DiskCache\n", "pipeline.campaign.cache"),
    ("pipeline/reconstruct/planted.py", "def f():\n    import xarray\n", "xarray"),
    ("pipeline/campaign/planted.py", "from studies import REGISTRY\n", "studies"),
    ("pipeline/campaign/planted.py", "from pipeline.fft import FFT2\n", "pipeline.fft"),
    ("pipeline/figures/planted.py", "from pipeline.optics.pwfs import PyramidModel\n", "pipeline.optics.pwfs"),
    ("pipeline/bench/planted.py", "from ..campaign import store\n", "pipeline.campaign"),
    ("pipeline/summaries/planted.py", "from studies.common import SOLVER_RECONSTRUCTORS\n", "studies.common"),
])
def test_a_planted_violation_is_found(tmp_path, where, source, expected):
    _copy_tree(tmp_path)
    (tmp_path / where).write_text(source)
    bad = violations(tmp_path)
    assert any(b.startswith(module_name(tmp_path / where, tmp_path) + " imports " + expected) for b in bad), bad


def test_a_planted_circle_is_found(tmp_path):
    _copy_tree(tmp_path)
    # the circle the engine once had: the config looked studies up, every study imports the config
    cfg = tmp_path / "pipeline" / "config.py"
    cfg.write_text(cfg.read_text() + "\n\ndef _planted():\n    from studies import REGISTRY\n")
    assert any("pipeline.config" in c and "studies" in c for c in cycles(tmp_path))


def test_a_planted_package_circle_is_found(tmp_path):
    _copy_tree(tmp_path)
    # the circle the report once made: it reads the registry, and a study imported its claims helpers
    study = tmp_path / "studies" / "fgs.py"
    study.write_text(study.read_text() + "\n\ndef _planted():\n    from pipeline.report import provenance\n")
    assert not cycles(tmp_path)
    assert ["pipeline.report", "studies", "pipeline.report"] in cycles(tmp_path, packages=True)
