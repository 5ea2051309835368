"""The package's long description (``readme`` in pyproject.toml): the README as a package index shows it.

A package index renders the description without the repository around it, so the README's relative
links and its image would not resolve there. This writes ``docs/long_description.md``: the README with
each line that is only an image dropped and each relative link replaced by its text (and the path it
pointed at, in code). ``tests/test_docs.py`` fails when the file is not this function of the README;
rerun ``.venv/bin/python docs/long_description.py`` after editing the README.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
OUT = ROOT / "docs" / "long_description.md"

ABSOLUTE = re.compile(r"^[a-z][a-z0-9+.-]*:", re.IGNORECASE)   # https:, mailto:, ...
IMAGE_LINE = re.compile(r"^!\[[^\]]*\]\(([^)\s]+)\)\s*$")
LINK = re.compile(r"(?<!!)\[([^\]]+)\]\(([^)\s]+)\)")


def unlink(match: re.Match) -> str:
    text, target = match[1], match[2]
    if ABSOLUTE.match(target):
        return match[0]
    path = target.split("#", 1)[0]
    if not path or path.strip("`") in text:
        return text
    return f"{text} (`{path}`)"


def render(readme: str) -> str:
    lines = []
    for line in readme.split("\n"):
        image = IMAGE_LINE.match(line)
        if image and not ABSOLUTE.match(image[1]):
            continue
        lines.append(LINK.sub(unlink, line))
    text = "\n".join(lines)
    return re.sub(r"\n{3,}", "\n\n", text)


def main() -> int:
    OUT.write_text(render(README.read_text()))
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
