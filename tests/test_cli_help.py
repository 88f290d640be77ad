"""``python -m pipeline --help`` (and ``-h``): the usage, every study, scale, system and executor, the commands
with their keys and where the keys are documented; none of Hydra's ``*_schema`` entries. ``--hydra-help`` is
Hydra's own help still."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli import COMMANDS
from studies import REGISTRY

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def helped() -> str:
    out = _run("--help")
    assert out.returncode == 0, out.stderr
    return out.stdout


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))


def test_help_lists_the_studies_scales_systems_and_executors(helped):
    assert helped.startswith("usage: python -m pipeline study=")
    listed = {line.split()[0] for line in helped.splitlines() if line.startswith("  ") and line.strip()}
    for name in list(REGISTRY) + ["all"] + _options("system") + _options("executor"):
        assert name in listed, f"{name} missing from --help"
    for scale in _options("scale"):
        assert scale in helped
    for name, study in REGISTRY.items():
        first = (sys.modules[study.schema.__module__].__doc__ or "").strip().split()[:3]
        assert " ".join(first) in helped, f"{name}: its docstring's first line is not its help line"
    assert {"local", "distributed", "slurm"} <= set(_options("executor"))


def test_help_shows_the_commands_and_their_keys(helped):
    for name, keys in COMMANDS.items():
        usage = [line for line in helped.splitlines() if line.strip().startswith(f"python -m pipeline {name} ")
                 or line.strip() == f"python -m pipeline {name}"]
        assert usage, f"{name} missing from --help"
        for key in keys:
            assert f"{key}=" in usage[0], f"{name}: {key} missing from its usage line"
    assert {"report", "collect", "keys"} <= set(COMMANDS)
    assert "docs/keys.md" in helped and "docs/command-line.md" in helped


def test_help_has_no_schema_entries(helped):
    assert "_schema" not in helped
    assert "Powered by Hydra" not in helped   # not Hydra's generic dump


def test_short_help_and_help_after_a_command_are_the_same(helped):
    for args in (("-h",), ("report", "--help"), ("study=linearity", "-h")):
        out = _run(*args)
        assert (out.returncode, out.stdout) == (0, helped), (args, out.stderr)


def test_hydra_help_still_works():
    out = _run("--hydra-help")
    assert out.returncode == 0, out.stderr
    assert "Hydra" in out.stdout and "--cfg" in out.stdout


def test_keys_writes_the_committed_reference(tmp_path):
    out = _run("keys", f"out={tmp_path / 'keys.md'}")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "keys.md").read_text() == (ROOT / "docs" / "keys.md").read_text(), \
        "docs/keys.md is out of date: python -m pipeline keys out=docs/keys.md"
    bad = _run("keys", "results_dir=x")
    assert bad.returncode == 2 and bad.stderr.startswith("error: results_dir: keys takes out=... only")
