"""The design document is the one the code cites: every "docs/design.md section N" in
the repository names a section that exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
NUMBER = r"\d+(?:\.\d+)?"
CITATION = re.compile(rf"design\.md\)?\s+sections?\s+({NUMBER}(?:(?:\s*,\s*|\s+and\s+|-)"
                      rf"{NUMBER})*)")


def _sections() -> set[str]:
    heads = re.findall(rf"^#{{2,3}} ({NUMBER})\.?\s", DESIGN.read_text(), flags=re.M)
    return set(heads)


def _citations() -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    for pattern in ("*.py", "*.md", "*.toml"):
        for path in ROOT.rglob(pattern):
            if ".git" in path.parts:
                continue
            for match in CITATION.finditer(path.read_text()):
                numbers = set(re.findall(NUMBER, match.group(1)))
                found.setdefault(str(path.relative_to(ROOT)), set()).update(numbers)
    return found


def test_the_design_document_has_numbered_sections():
    sections = _sections()
    assert {str(n) for n in range(1, 14)} <= sections
    assert {"4.1", "5.2", "8.2", "10.1", "13.1", "13.10"} <= sections


def test_every_citation_of_the_design_document_names_a_section():
    sections = _sections()
    citations = _citations()
    assert "swarm_envs/metrics.py" in citations and "tests/test_control.py" in citations
    missing = {path: sorted(numbers - sections) for path, numbers in citations.items()
               if numbers - sections}
    assert not missing, missing
