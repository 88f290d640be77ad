"""One number per fact: where a user page quotes the published report (a line that links it, the README's
generated claims table), every number it quotes is the report's. History and dated measurements live in
docs/dev/, which this does not read."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "reproduction" / "report.md"
USER_PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]      # not dev/, not reproduction/

_NUMBER = re.compile(r"(?<![\w.])\d+\.\d+(?:e[+-]?\d+)?(?![\w])")
_LINKS_REPORT = re.compile(r"\]\((?:\.\./|docs/)?(?:reproduction/)?report\.md(?:#[^)]*)?\)")


def _numbers(text: str) -> set[str]:
    return set(_NUMBER.findall(text))


def quoting_lines(text: str) -> list[str]:
    """The lines of a page that quote the report: those that link ``reproduction/report.md``."""
    return [ln for ln in text.splitlines() if _LINKS_REPORT.search(ln.replace("docs/reproduction/", "reproduction/"))]


def test_the_checker_finds_quotes_and_numbers():
    page = "GS reaches 0.668 rad ([report](reproduction/report.md#closed_loop)).\nOur sweep: 6.42 rad.\n"
    assert quoting_lines(page) == ["GS reaches 0.668 rad ([report](reproduction/report.md#closed_loop))."]
    assert _numbers("after 12 steps GS 0.668 rad, 1e+08 photons, Z19, v1.2.3, 4.67×") == {"0.668", "4.67"}


def test_every_number_a_user_page_quotes_from_the_report_is_the_reports():
    report = _numbers(REPORT.read_text(encoding="utf-8"))
    wrong = []
    for page in USER_PAGES:
        for line in quoting_lines(page.read_text(encoding="utf-8")):
            wrong += [f"{page.relative_to(ROOT)}: {n} in {line.strip()[:80]!r}" for n in _numbers(line) - report]
    assert not wrong, wrong


def test_the_readmes_claims_table_is_the_reports():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme[readme.index("<!-- claims:begin -->"):readme.index("<!-- claims:end -->")]
    rows = [ln for ln in block.splitlines() if ln.startswith("| ") and not ln.startswith("| study |")]
    report = REPORT.read_text(encoding="utf-8")
    assert len(rows) >= 20
    missing = [r[:80] for r in rows if r not in report]
    assert not missing, missing
