"""mkdocs hooks (``hooks:`` in mkdocs.yml): what the site adds to its markdown pages when it is built.

- ``on_files``: the published figures, GIFs and reports under ``results/`` become files of the site,
  at the same paths below the site's root as below the repository's, and the command-line reference
  (``reference/cli.md``) is generated from ``study.cli.build_parser()``, in place of the committed
  ``docs/reference/cli.md``, which says so to a reader of the repository.
- ``on_page_markdown``: a link that leaves ``docs/`` for ``results/`` (``../results/...``, which is
  where the file lies in the repository, so that GitHub renders the page too) is pointed at the
  site's copy; a ``::: package.name`` line of the API page whose package does not export ``name`` is
  pointed at the module that defines it.
- ``on_page_content``: the Sphinx roles of the docstrings (``:func:`x```) are dropped, leaving the code.

Every problem is a ``PluginError``, which fails the build: an option without help, an API name found
in no module or in several.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import posixpath
import re
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
SERVED = "results"                                   # a repository folder whose files the site serves
SERVED_SUFFIXES = (".png", ".gif", ".md")            # its figures, GIFs and reports
CLI_PAGE = "reference/cli.md"
PROG = "duel2d-league"

# --- files -------------------------------------------------------------------------------------


def on_files(files: Files, config: Any) -> Files:
    for path in sorted((ROOT / SERVED).rglob("*")):
        if path.suffix in SERVED_SUFFIXES and path.is_file():
            files.append(File.generated(config, path.relative_to(ROOT).as_posix(), abs_src_path=str(path)))
    stub = files.get_file_from_path(CLI_PAGE)   # docs/reference/cli.md: what GitHub shows in the page's place
    if stub is not None:
        files.remove(stub)
    files.append(File.generated(config, CLI_PAGE, content=cli_reference()))
    return files


# --- links -------------------------------------------------------------------------------------

LINK = re.compile(r"(\]\()([^)\s#]+)((?:#[^)\s]*)?(?:\s+\"[^\"]*\")?\))")
FENCE = re.compile(r"^\s*(```|~~~)")
API_LINE = re.compile(r"^(:::\s+)([\w.]+)\s*$", re.MULTILINE)


def repository_path(page_file: File) -> str | None:
    """Where a page lies in the repository (``docs/env.md``, ``results/paper/REPORT.md``); None if generated."""
    if not page_file.abs_src_path:
        return None
    return Path(page_file.abs_src_path).resolve().relative_to(ROOT).as_posix()


def site_link(target: str, page_file: File) -> str:
    """``target`` as the site resolves it from the page: a path into ``results/`` is made relative to the
    page's place on the site; any other link is left to mkdocs (which checks it)."""
    where = repository_path(page_file)
    if where is None or re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("/"):
        return target
    in_repository = posixpath.normpath(posixpath.join(posixpath.dirname(where), target))
    if not (in_repository + "/").startswith(SERVED + "/"):
        return target
    return posixpath.relpath(in_repository, posixpath.dirname(page_file.src_uri) or ".")


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    lines, fenced = [], False
    for line in markdown.split("\n"):
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            line = LINK.sub(lambda m: m[1] + site_link(m[2], page.file) + m[3], line)
        lines.append(line)
    return API_LINE.sub(lambda m: m[1] + defining_path(m[2]), "\n".join(lines))


def defining_path(name: str) -> str:
    """``package.name`` as the package exports it if it does; else ``package.module.name`` of the one module
    below the package that defines ``name``. A longer dotted name is left as it is."""
    top, _, rest = name.partition(".")
    if not rest or "." in rest:
        return name
    package = importlib.import_module(top)
    if hasattr(package, rest):
        return name
    found = []
    for info in pkgutil.walk_packages(package.__path__, top + "."):
        if info.name.rsplit(".", 1)[-1] == "__main__":
            continue
        module = importlib.import_module(info.name)
        value = vars(module).get(rest)
        if value is not None and getattr(value, "__module__", None) == info.name:
            found.append(info.name)
    if len(found) != 1:
        raise PluginError(f"API page: {name!r} is defined in {len(found)} modules of {top} ({', '.join(found)}); "
                          f"name one")
    return f"{found[0]}.{rest}"


# --- docstrings --------------------------------------------------------------------------------

ROLE = re.compile(r":(?:func|mod|class|meth|attr|data|obj|exc|const):(?=<code)")


def on_page_content(html: str, page: Any, config: Any, files: Files) -> str:
    return ROLE.sub("", html)


# --- the command-line reference ----------------------------------------------------------------


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The command-line reference page: every subcommand of ``duel2d-league`` (of ``parser``, by default
    ``study.cli.build_parser()``'s) with its description and a table of its arguments (what each takes,
    its default, its help), read from the parsers themselves."""
    if parser is None:
        from study.cli import build_parser

        parser = build_parser()
    [commands] = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    summaries = {action.dest: action.help for action in commands._choices_actions}
    lines = ["# Command-line reference", "",
             f"Generated from the parsers of `{PROG}` (`study.cli.build_parser()`) when this site is built; "
             f"`{PROG} COMMAND --help` prints the same. Ranges are those the options' types accept.", "",
             "| command | what it does |", "| --- | --- |"]
    for name in commands.choices:
        lines.append(f"| [`{name}`](#{PROG}-{name}) | {cell(required_text(summaries.get(name), name))} |")
    for name, sub in commands.choices.items():
        lines += ["", f"## {PROG} {name}", "", paragraphs(required_text(sub.description, f"{name}: description")),
                  "", "| argument | takes | default | description |", "| --- | --- | --- | --- |"]
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            lines.append("| " + " | ".join(cell(text) for text in (
                argument_name(action), takes(action), default(action),
                required_text(expanded_help(sub, action), f"{name} {'/'.join(action.option_strings) or action.dest}")
            )) + " |")
    return "\n".join(lines) + "\n"


def required_text(text: str | None, what: str) -> str:
    if not text or not text.strip():
        raise PluginError(f"command-line reference: {PROG} {what} has no help text")
    return text


def expanded_help(parser: argparse.ArgumentParser, action: argparse.Action) -> str | None:
    """The help as ``--help`` prints it (``%(default)s`` and the like filled in)."""
    if action.help is None:
        return None
    return parser._get_formatter()._expand_help(action)


def argument_name(action: argparse.Action) -> str:
    if action.option_strings:
        return ", ".join(f"`{option}`" for option in action.option_strings)
    return f"`{action.metavar or action.dest}`"


def takes(action: argparse.Action) -> str:
    if action.nargs == 0:
        return "a flag"
    metavar = " ".join(action.metavar) if isinstance(action.metavar, tuple) else action.metavar
    if action.choices is not None:
        text = "one of " + ", ".join(f"`{choice}`" for choice in action.choices)
    else:
        text = f"`{metavar or action.dest.upper()}`: {value_kind(action.type)}"
    counts = {None: "", "?": " (optional)", "*": " (any number)", "+": " (one or more)"}
    if isinstance(action.nargs, int):
        return f"{action.nargs} values: {text}"
    return text + counts.get(action.nargs, "")


def value_kind(kind: Any) -> str:
    """What an argparse type accepts: named for plain types, the docstring of a documented one, and for an
    integer type the range of integers it accepts, found by calling it."""
    if kind is None:
        return "text"
    plain = {int: "an integer", float: "a number", Path: "a path", str: "text"}
    if kind in plain:
        return plain[kind]
    doc = (getattr(kind, "__doc__", None) or "").strip().split("\n\n")[0]
    doc = " ".join(doc.replace("An argparse type:", "").split()).rstrip(".")
    numbers = integer_range(kind)
    parts = [doc] if doc else []
    if numbers is not None and not doc:
        parts.append(numbers)
    elif numbers is not None:
        parts.append(f"accepts the integers {numbers}")
    if not parts:
        raise PluginError(f"command-line reference: cannot say what the type {kind!r} accepts")
    return "; ".join(parts)


def accepts(kind: Any, text: str) -> bool:
    try:
        kind(text)
    except (argparse.ArgumentTypeError, ValueError, TypeError):
        return False
    return True


def integer_range(kind: Any) -> str | None:
    """``"1 to 1000"``, ``"at least 0"``: the integers ``kind`` accepts, if it accepts integers and rejects
    words (a type of text accepts integers too)."""
    if accepts(kind, "word") or not any(accepts(kind, str(n)) for n in range(-2, 11)):
        return None
    low = next((n for n in range(-2, 11) if accepts(kind, str(n))), None)
    if low == -2 and accepts(kind, str(-2 ** 63)):
        return "any integer"
    if accepts(kind, str(2 ** 63)):
        return f"an integer of at least {low}"
    top, bottom = 2 ** 63, low   # bottom accepted, top refused: the largest accepted lies between
    while top - bottom > 1:
        middle = (top + bottom) // 2
        bottom, top = (middle, top) if accepts(kind, str(middle)) else (bottom, middle)
    return f"{low} to {bottom}"


def default(action: argparse.Action) -> str:
    if action.required or (not action.option_strings and action.nargs not in ("?", "*")):
        return "required"
    value = action.default
    if action.nargs == 0:
        return "off" if not value else "on"
    if value is None or value == argparse.SUPPRESS:
        return "none (see description)"
    if isinstance(value, list | tuple):
        return ", ".join(f"`{v}`" for v in value) if value else "none"
    return f"`{value}`"


def cell(text: str) -> str:
    """Text for a markdown table cell: one line, Sphinx roles dropped, and outside code spans the
    characters that tables and HTML take escaped and docs/model.md linked."""
    text = " ".join(text.split()).replace("``", "`")
    text = re.sub(r":\w+:`([^`]*)`", r"`\1`", text)
    parts = text.split("`")
    for i in range(0, len(parts), 2):   # outside code spans
        part = parts[i].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("*", "\\*")
        parts[i] = re.sub(r"docs/model\.md", "[docs/model.md](../model.md)", part)
    return "`".join(parts).replace("|", "\\|")


def paragraphs(text: str) -> str:
    return "\n\n".join(cell(part) for part in re.split(r"\n\s*\n", text.strip()))
