"""Every relative link in the docs a user is pointed to reaches a file, and its #anchor a heading.

A moved or renamed page breaks links silently on GitHub; this finds them at `make test`.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# [text](target) and ![alt](target); the target ends at the first space or closing paren.
LINK_RE = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING_RE = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$")
EXTERNAL = ("http://", "https://", "mailto:")


def doc_files(root: Path) -> list[Path]:
    files = [root / "README.md", root / "CHANGELOG.md"]
    files += sorted((root / "docs").rglob("*.md"))
    return [f for f in files if f.is_file()]


def prose_lines(text: str) -> list[str]:
    """The lines outside code: fenced blocks and indented blocks hold commands, not links."""
    lines: list[str] = []
    fenced = False
    previous_blank = True
    in_indented = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            continue
        blank = not line.strip()
        if line.startswith("    ") and (previous_blank or in_indented):
            in_indented = True
            continue
        if not blank:
            in_indented = False
        previous_blank = blank
        lines.append(line)
    return lines


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"[^\w\- ]", "", text.lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    found: set[str] = set()
    for line in prose_lines(path.read_text(encoding="utf-8")):
        m = HEADING_RE.match(line)
        if m:
            found.add(anchor(m.group(1)))
    return found


def broken_links(path: Path) -> list[str]:
    broken: list[str] = []
    for line in prose_lines(path.read_text(encoding="utf-8")):
        for target in LINK_RE.findall(line):
            if target.startswith(EXTERNAL):
                continue
            file_part, _, fragment = target.partition("#")
            linked = path if not file_part else (path.parent / file_part).resolve()
            if not linked.exists():
                broken.append(f"{target}: no such file")
            elif fragment and linked.suffix == ".md" and fragment not in anchors(linked):
                broken.append(f"{target}: no heading #{fragment} in {linked.name}")
    return broken


@pytest.mark.parametrize("doc", doc_files(ROOT), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(doc: Path) -> None:
    assert broken_links(doc) == []


def test_the_docs_a_user_is_pointed_to_exist() -> None:
    names = {str(p.relative_to(ROOT)) for p in doc_files(ROOT)}
    assert {"README.md", "CHANGELOG.md", "docs/guide.md", "docs/SAFETY.md"} <= names


def test_a_missing_file_and_a_missing_heading_are_found(tmp_path: Path) -> None:
    (tmp_path / "other.md").write_text("# Other page\n\n## A section\n", encoding="utf-8")
    doc = tmp_path / "doc.md"
    doc.write_text(
        "# Doc\n\n"
        "[ok](other.md) [ok](other.md#a-section) [ok](#doc) [web](https://example.org/x)\n"
        "[gone](missing.md) [bad](other.md#no-such-section)\n\n"
        "    [in code](not-checked.md)\n",
        encoding="utf-8",
    )
    assert broken_links(doc) == [
        "missing.md: no such file",
        "other.md#no-such-section: no heading #no-such-section in other.md",
    ]


def test_anchors_follow_githubs_rule() -> None:
    assert anchor("3. First drive") == "3-first-drive"
    assert anchor("The VESC's own timeout") == "the-vescs-own-timeout"
    assert anchor("Operate: logs, systemd, Foxglove") == "operate-logs-systemd-foxglove"
    assert anchor("`lidar.republish` and its cost") == "lidarrepublish-and-its-cost"


def test_the_guide_reaches_the_first_drive_within_150_lines() -> None:
    lines = (ROOT / "docs" / "guide.md").read_text(encoding="utf-8").splitlines()
    first_drive = lines.index("## 3. First drive")
    start = lines.index("    sudo systemctl start automata", first_drive)
    assert first_drive < start < 150


def test_the_readme_stays_short_and_points_to_the_guide() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 180
    assert "(docs/guide.md#3-first-drive)" in text
