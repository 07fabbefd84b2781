"""What the code and the README cite is in the repository: docs/design.md and its sections."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CITE = re.compile(r"docs/design\.md((?:,? ?§\d+)*)")


def tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split()
    return [ROOT / f for f in out if f.endswith((".py", ".md", ".toml")) and (ROOT / f).is_file()]


def test_every_cited_section_of_the_design_document_exists() -> None:
    design = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    sections = set(re.findall(r"^## (\d+)\. ", design, flags=re.M))
    assert sections == {str(i) for i in range(1, 10)}
    cited: dict[str, set[str]] = {}
    for path in tracked_text_files():
        for m in CITE.finditer(path.read_text(encoding="utf-8", errors="replace")):
            for sec in re.findall(r"§(\d+)", m.group(1)):
                cited.setdefault(sec, set()).add(str(path.relative_to(ROOT)))
    assert cited, "nothing cites docs/design.md"
    missing = {sec: sorted(where) for sec, where in cited.items() if sec not in sections}
    assert not missing, missing


def test_nothing_cites_a_design_file_outside_the_repository() -> None:
    stray = [str(p.relative_to(ROOT)) for p in tracked_text_files()
             if re.search(r"(?<![/\w])DESIGN\.md", p.read_text(encoding="utf-8", errors="replace"))]
    assert stray == [], stray
