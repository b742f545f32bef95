"""The docs stay a front page and a set of subject pages, and label figures by dates or versions."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _texts():
    for p in [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "src").rglob("*.py")]:
        yield p, p.read_text()
    for p in (ROOT / "src" / "d2m2n" / "checkpoints").glob("*.json"):
        yield p, p.read_text()


def test_no_figure_is_labelled_by_a_stretch_of_work_history():
    pattern = re.compile(r"\bsessions?\s+\d", re.IGNORECASE)
    found = [
        f"{p.relative_to(ROOT)}: {m.group(0)}" for p, t in _texts() for m in pattern.finditer(t)
    ]
    assert not found, found


def test_the_readme_is_a_front_page_and_links_every_subject_page():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    pages = (
        *("world", "planner", "memory", "baselines", "scale", "bodies", "results"),
        *("robustness", "full-reproduction"),
    )
    for page in pages:
        assert f"docs/{page}.md" in readme and (ROOT / "docs" / f"{page}.md").is_file()


def test_no_file_cites_a_document_the_repository_lacks():
    """Every rule the code follows is written in the repository's own docs: nothing cites the
    specification or the folders beside the checkout."""
    pattern = re.compile(r"\bSPEC\b|\.\./shared")
    texts = [*_texts(), *((p, p.read_text()) for p in (ROOT / "tests").glob("*.py"))]
    found = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p, t in texts
        if p.name != "test_docs.py"
        for m in pattern.finditer(t)
    ]
    assert not found, found
