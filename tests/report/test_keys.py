"""The key reference: ``docs/keys.md`` is what :mod:`pipeline.report.keys` writes now, every field of every schema
has a description, and the reference lists exactly the keys Hydra composes, with the values it composes."""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from pipeline.report import keys as keyref
from pipeline.config import Config, SystemConfig, register
from studies import REGISTRY

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "keys.md"
SCALES = ("smoke", "quick", "paper")


def _schemas():
    return [Config] + [s.schema for s in REGISTRY.values()]


def test_the_committed_reference_is_what_the_generator_writes():
    now = keyref.document()
    committed = DOC.read_text() if DOC.exists() else ""
    diff = "".join(list(difflib.unified_diff(committed.splitlines(True), now.splitlines(True), "docs/keys.md",
                                             "generated"))[:40])
    assert committed == now, f"docs/keys.md is out of date: regenerate it with `{keyref.REGENERATE}`\n{diff}"


def test_every_field_of_every_schema_has_a_description():
    missing = sorted({f"{cls.__module__}.{cls.__qualname__}.{name}"
                      for schema in _schemas() for cls, name, text in keyref.schema_fields(schema) if not text})
    assert not missing, ("fields without a comment (add one beside or above the field, with its unit): "
                         + ", ".join(missing))


@pytest.mark.parametrize("comment, description, unit", [
    ("    x: int = 1   # pupil-image centre distance, pupil diameters; pyramid3: ...",
     "pupil-image centre distance, pupil diameters; pyramid3: ...", "pupil diameters"),
    ("    x: int = 1   # the reference wavelength, metres", "the reference wavelength, metres", "metres"),
    ("    x: int = 1   # explicit input rms levels (rad), instead", "explicit input rms levels (rad), instead", "rad"),
    ("    x: int = 1   # worker jobs kept running", "worker jobs kept running", ""),
    ("    # above it, rad rms\n    x: int = 1", "above it, rad rms", "rad rms"),
    ("    x: int = 1   # continued\n    #              here\n    y: int = 2   # own", "continued here", ""),
    ("    # a section heading\n    x: int = 1   # its own", "its own", ""),
])
def test_descriptions_and_units_are_read_from_the_comments(tmp_path, monkeypatch, comment, description, unit):
    path = tmp_path / "planted_schema.py"
    path.write_text("from dataclasses import dataclass\n\n\n@dataclass\nclass Planted:\n" + comment + "\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    mod = importlib.import_module("planted_schema")
    try:
        got = keyref.descriptions(mod.Planted)["x"]
    finally:
        sys.modules.pop("planted_schema", None)
        keyref._source.cache_clear()
    assert (got, keyref.unit(got)) == (description, unit)


def _leaves(node: DictConfig, prefix: str = "") -> set[str]:
    """The keys of a composed config: a structured (dataclass) node is walked, anything else is one key."""
    out = set()
    for key in node.keys():
        child = node._get_node(key)
        if isinstance(child, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(child)):
            out |= _leaves(child, f"{prefix}{key}.")
        else:
            out.add(f"{prefix}{key}")
    return out


@pytest.fixture(scope="module")
def composed():
    """Each study composed as the command line composes it, at one scale each (the scales taken in turn)."""
    register(REGISTRY.values())
    GlobalHydra.instance().clear()
    out = {}
    try:
        with initialize_config_module(config_module="conf", version_base="1.3"):
            for i, name in enumerate(REGISTRY):
                scale = SCALES[i % len(SCALES)]
                out[name] = scale, compose(config_name="config", overrides=[f"study={name}", f"scale={scale}"])
    finally:
        GlobalHydra.instance().clear()
    return out


@pytest.mark.parametrize("name", list(REGISTRY))
def test_the_reference_lists_the_keys_hydra_composes(composed, name):
    _, cfg = composed[name]
    listed = keyref.keys_of(REGISTRY[name])
    assert len(listed) == len(set(listed))
    assert set(listed) == _leaves(cfg), \
        f"regenerate docs/keys.md ({keyref.REGENERATE}) and check pipeline/report/keys.py"


@pytest.mark.parametrize("name", list(REGISTRY))
def test_the_reference_values_are_those_hydra_composes(composed, name):
    scale, cfg = composed[name]
    study, system = keyref.study_values(REGISTRY[name], scale)
    assert OmegaConf.to_container(cfg.study, resolve=False) == study
    default_system = keyref._values(SystemConfig, keyref._yaml(keyref.CONF / "system" / "seal.yaml"), system)
    assert OmegaConf.to_container(cfg.system, resolve=False) == default_system


def test_a_field_added_without_regenerating_fails_the_check(tmp_path):
    """The equality check can fail: a planted field (a copy of the package) changes the generated reference."""
    for top in ("pipeline", "studies", "conf"):
        shutil.copytree(ROOT / top, tmp_path / top, ignore=shutil.ignore_patterns("__pycache__"))
    cfg = tmp_path / "pipeline" / "config.py"
    text = cfg.read_text()
    anchor = "    pupil_px: int = 106"
    assert anchor in text
    cfg.write_text(text.replace(anchor, "    planted_px: int = 3\n" + anchor, 1))
    probe = ("import json; from pipeline.report import keys as keyref; from pipeline.config import Config; "
             "doc = keyref.document(); "
             "print(json.dumps({'doc': doc, 'where': keyref.__file__, "
             "'missing': [f for c, f, d in keyref.schema_fields(Config) if not d]}))")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["where"].startswith(str(tmp_path)), got["where"]
    assert "`system.planted_px`" in got["doc"] and got["doc"] != DOC.read_text()
    assert got["missing"] == ["planted_px"]
