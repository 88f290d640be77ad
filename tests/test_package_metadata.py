"""The package's basics agree with each other: its licence file, its citation file and pyproject.toml."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _pyproject(key: str) -> str:
    m = re.search(rf'^{key} = (?:\{{ text = )?"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    assert m, f"pyproject.toml: no {key}"
    return m.group(1)


def test_the_licence_file_is_the_licence_pyproject_declares():
    assert _pyproject("license") == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License\n")


def test_the_citation_file_names_this_version_its_licence_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == _pyproject("version") and cff["license"] == _pyproject("license")
    paper = cff["preferred-citation"]
    tex = (ROOT.parent / "shared" / "paper" / "chambouleyron-gs-npwfs.tex")
    assert paper["type"] == "article" and paper["authors"][0]["family-names"] == "Chambouleyron"
    if tex.exists():   # the paper's own title, as the specification spells it (dashes aside)
        title = re.search(r"\\title\{([^}]+)\}", tex.read_text()).group(1)
        assert paper["title"] == title.replace("–", "-")
