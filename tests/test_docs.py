"""The README and the documentation site (docs/, mkdocs.yml) say what the code does.

- Every fenced code block in README.md and docs/ is run here, each in a fresh process in a temporary
  directory, or is marked as not run with its reason (docs/contributing.md, "Code blocks are run"): an
  HTML comment right above its fence, ``<!-- not run: REASON -->``; ``<!-- requires: MODULE, ... -->``
  skips it where a module is missing; ``<!-- small: OLD -> NEW -->`` replaces OLD by NEW to run it at a
  small size, unless DUEL2D_DOCS_FULL=1 asks for the blocks as written.
- Every relative link of the README and the pages names a file of the repository.
- The README stays short, its test command is CI's, its table of commands is the command line's, and
  the package's long description is the README as docs/long_description.py renders it for an index.
- docs/hooks.py, which builds the command-line reference and serves results/ on the site, does what it
  says (the site's strict build, in CI, checks the rest).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
DERIVED = {DOCS / "long_description.md"}   # the README again, for the package index: its blocks are the README's
PAGES = [README, *sorted(p for p in DOCS.rglob("*.md") if p not in DERIVED)]
FULL = os.environ.get("DUEL2D_DOCS_FULL") == "1"
RUNNABLE = ("python", "bash")
README_LINES = 200

FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>```+|~~~+)\s*(?P<lang>[\w+-]*)\s*$")
MARKER = re.compile(r"^\s*<!--\s*(?P<kind>not run|requires|small):\s*(?P<text>.*?)\s*-->\s*$")


@dataclass
class Block:
    path: Path
    line: int                      # the opening fence's line, from 1
    lang: str
    code: str
    not_run: str | None = None     # the reason, where the block is marked as not run
    requires: list[str] = field(default_factory=list)
    small: list[tuple[str, str]] = field(default_factory=list)

    @property
    def name(self) -> str:
        where = f"{self.path.relative_to(ROOT)}:{self.line}"
        return "-".join([where, *self.requires])

    def runnable_code(self) -> str:
        code = self.code
        if not FULL:
            for old, new in self.small:
                code = code.replace(old, new)
        return code


def blocks_of(path: Path) -> list[Block]:
    """The fenced code blocks of a markdown file, with the marker comments on the lines right above each."""
    lines = path.read_text().split("\n")
    found, i = [], 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        indent, fence = opening["indent"], opening["fence"]
        end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == fence)
        code = "\n".join(line[len(indent):] if line.startswith(indent) else line for line in lines[i + 1:end])
        block = Block(path, i + 1, opening["lang"], code + "\n")
        above = i - 1
        while above >= 0 and (marker := MARKER.match(lines[above])):
            kind, text = marker["kind"], marker["text"]
            if kind == "not run":
                block.not_run = text
            elif kind == "requires":
                block.requires += [name.strip() for name in text.split(",") if name.strip()]
            else:
                old, arrow, new = text.partition(" -> ")
                assert arrow, f"{block.name}: a small: comment reads 'OLD -> NEW', got {text!r}"
                block.small.insert(0, (old, new))
            above -= 1
        found.append(block)
        i = end + 1
    return found


BLOCKS = [block for path in PAGES for block in blocks_of(path)]
RUN = [block for block in BLOCKS if block.not_run is None]


def test_the_pages_have_code_blocks_to_check():
    assert any(b.path == README for b in BLOCKS) and any(b.path != README for b in RUN)


@pytest.mark.parametrize("block", BLOCKS, ids=[b.name for b in BLOCKS])
def test_every_code_block_is_run_or_marked_with_a_reason(block):
    if block.not_run is not None:
        assert block.not_run.strip(), f"{block.name}: 'not run:' needs its reason"
        assert not block.small and not block.requires, f"{block.name}: a block not run has nothing to shrink"
        return
    assert block.lang in RUNNABLE, f"{block.name}: a {block.lang or 'plain'} block can only be marked as not run"
    for old, _ in block.small:
        assert old in block.code, f"{block.name}: 'small:' replaces {old!r}, which the block does not hold"


@pytest.mark.parametrize("block", RUN, ids=[b.name for b in RUN])
def test_code_block_runs(block, tmp_path):
    """Each block in a fresh process, in an empty directory but for a link to the venv (the bash blocks
    call .venv/bin/...), single-threaded, with a display-less matplotlib."""
    for module in block.requires:
        try:
            present = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:   # a parent package is missing
            present = False
        if not present:
            pytest.skip(f"needs {module} (an optional extra)")
    (tmp_path / ".venv").symlink_to(Path(sys.prefix), target_is_directory=True)
    script = tmp_path / ("block.py" if block.lang == "python" else "block.sh")
    script.write_text(block.runnable_code())
    command = [sys.executable, str(script)] if block.lang == "python" else ["bash", "-euo", "pipefail", str(script)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg", "CI": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{block.name} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"


# --- links ---------------------------------------------------------------------------------------

LINK = re.compile(r"(?<![\\`])\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def relative_links(path: Path) -> list[str]:
    return [target for target in LINK.findall(strip_code(path.read_text()))
            if not re.match(r"^[a-z][a-z0-9+.-]*:", target) and not target.startswith("#")]


def strip_code(text: str) -> str:
    """Markdown without its fenced blocks and code spans (a link written inside code is not a link)."""
    text = re.sub(r"^(\s*)(```+|~~~+).*?^\1\2\s*$", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


@pytest.mark.parametrize("path", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_relative_links_name_files_of_the_repository(path):
    """As GitHub resolves them: from the page's folder, to a file that exists, inside the repository."""
    for target in relative_links(path):
        resolved = (path.parent / target.split("#", 1)[0]).resolve()
        assert resolved.is_relative_to(ROOT), f"{path.name}: {target} points outside the repository"
        assert resolved.exists(), f"{path.name}: {target} names no file"


NAMED = re.compile(r"^(?:duel2d|agents|league|study|tests|bench|configs|results|docs)(?:[./][\w.-]+)+/?$")
FILE_SUFFIXES = (".py", ".md", ".toml", ".csv", ".pt", ".png", ".gif", ".txt")
SPECIFICATION = DOCS / "model.md"   # the specification's own owners keep its file names


@pytest.mark.parametrize("path", [p for p in PAGES if p != SPECIFICATION],
                         ids=[str(p.relative_to(ROOT)) for p in PAGES if p != SPECIFICATION])
def test_the_files_and_names_in_code_are_the_repositorys(path):
    """What a page writes in code as a repository path (``agents/stacked.py``, ``results/hard/``) exists, and
    a dotted Python name (``agents.stacked.bf16_path``, ``league.load_policy``) imports: a module moved or a
    function renamed fails here instead of leaving the page behind."""
    import importlib

    for span in set(re.findall(r"`([^`\n]+)`", path.read_text())):
        name = span.removesuffix("()")
        if not NAMED.match(name) or re.search(r"[*{}<>]|[A-Z]{3,}", name):
            continue                                        # a pattern or a placeholder, not a name
        if "/" in name:
            if name.endswith("/") or name.endswith(FILE_SUFFIXES):
                assert (ROOT / name).exists(), f"{path.name}: `{span}` names no file of the repository"
        elif not name.endswith(FILE_SUFFIXES):
            parts, value = name.split("."), None
            for found in range(len(parts), 0, -1):   # the longest prefix that is a module
                try:
                    value = importlib.import_module(".".join(parts[:found]))
                    break
                except ImportError:
                    continue
            for attribute in parts[found:]:
                assert hasattr(value, attribute), f"{path.name}: `{span}`: no {attribute} in {value!r}"
                value = getattr(value, attribute)


# --- the README ------------------------------------------------------------------------------------

def test_the_readme_is_short():
    assert len(README.read_text().splitlines()) <= README_LINES


def test_the_readme_test_command_is_what_ci_runs_last():
    """The README's set-up block ends with the test command, and .ci/run's last line is that command."""
    [setup] = [b for b in BLOCKS if b.path == README and "bash .ci/setup" in b.code]
    command = setup.code.strip().splitlines()[-1].split("&&", 1)[1].strip()
    assert command == ".venv/bin/python -m pytest -q -n 2"
    assert (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1] == command
    assert BLOCKS[0] is setup, "the README's first code block is its set-up"


def test_the_readme_commands_table_is_the_command_line():
    """One row per subcommand of duel2d-league, in the parser's order, with the parser's own summary."""
    from study.cli import build_parser

    [commands] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    text = README.read_text()
    rows = [line for line in text[text.index("| command | what it does |"):].splitlines()[2:] if line.startswith("|")]
    rows = rows[:next((i for i, row in enumerate(rows) if not row.startswith("| `")), len(rows))]
    table = [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]
    assert [row[0].strip("`") for row in table] == list(commands.choices)
    assert [row[1] for row in table] == [action.help for action in commands._choices_actions]


def test_the_long_description_is_the_readme_without_what_an_index_cannot_resolve():
    sys.path.insert(0, str(DOCS))
    try:
        import long_description
    finally:
        sys.path.remove(str(DOCS))
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["readme"] == {"file": "docs/long_description.md", "content-type": "text/markdown"}
    written = (ROOT / project["readme"]["file"]).read_text()
    assert written == long_description.render(README.read_text()), \
        "docs/long_description.md is stale: run .venv/bin/python docs/long_description.py"
    targets = re.findall(r"\]\(([^)\s]+)", strip_code(written))
    assert all(re.match(r"^https?://", target) for target in targets), targets
    assert "<img" not in written


# --- docs/hooks.py ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hooks():
    pytest.importorskip("mkdocs", reason="the docs extra: pip install -e '.[docs]'")
    sys.path.insert(0, str(DOCS))
    try:
        import hooks as module
    finally:
        sys.path.remove(str(DOCS))
    return module


def test_the_cli_reference_has_every_command_and_option(hooks):
    from study.cli import build_parser

    page = hooks.cli_reference()
    [commands] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    for name, parser in commands.choices.items():
        section = page[page.index(f"\n## duel2d-league {name}\n"):]
        section = section[:section.find("\n## ", 1) if "\n## " in section[1:] else len(section)]
        for action in parser._actions:
            if not isinstance(action, argparse._HelpAction):
                assert f"`{(action.option_strings or [action.metavar or action.dest])[0]}`" in section, (name, action)


def test_the_cli_reference_refuses_an_option_without_help(hooks):
    from mkdocs.exceptions import PluginError

    parser = argparse.ArgumentParser(prog="duel2d-league")
    sub = parser.add_subparsers().add_parser("demo", help="a command", description="a command")
    sub.add_argument("--size", type=int)
    with pytest.raises(PluginError, match="demo --size"):
        hooks.cli_reference(parser)


def test_the_cli_reference_finds_the_range_of_an_integer_type(hooks):
    from study.cli.options import count, seed_arg

    assert hooks.integer_range(count(1)) == "an integer of at least 1"
    assert hooks.integer_range(seed_arg) == f"0 to {2 ** 32 - 1}"
    assert hooks.integer_range(str) is None


def test_a_page_reaches_results_as_on_github(hooks):
    from mkdocs.structure.files import File

    page = File("studies/paper.md", str(DOCS), "site", use_directory_urls=True)
    assert hooks.site_link("../../results/paper/win_rate.png", page) == "../results/paper/win_rate.png"
    assert hooks.site_link("../training.md", page) == "../training.md"
    report = File("results/paper/REPORT.md", str(ROOT), "site", use_directory_urls=True)
    assert hooks.site_link("win_rate.png", report) == "win_rate.png"
