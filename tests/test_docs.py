"""The project's Markdown is read in a user's clone: every path outside the tree it names (`../x`, an
absolute /work path) must be a file of the repository, seen from the page or from the repository root
(where the commands run)."""
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def markdown_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "*.md"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [REPO / p for p in out.split()]


def test_no_markdown_names_a_path_outside_the_repository():
    outside = re.compile(r"(?<![\w/.])(\.\./[\w./-]+|/work/[\w./-]+)")
    found = []
    for md in markdown_files():
        for lineno, line in enumerate(md.read_text().splitlines(), 1):
            for m in outside.finditer(line):
                here = [(base / m.group(1)).resolve() for base in (md.parent, REPO)]
                if not any(t.is_relative_to(REPO) and t.exists() for t in here):
                    found.append(f"{md.relative_to(REPO)}:{lineno}: {m.group(1)}")
    assert not found, "paths outside the repository (a user's clone has none of them):\n" + "\n".join(found)
