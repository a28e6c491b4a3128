"""Every program's --help: the description is its module docstring's whole first paragraph (a
complete sentence, not its first line cut off; or the whole docstring, as written) and every option
and positional says what it is."""

import argparse
import ast

import pytest

from tool_modules import TOOLS, load_tool
from vilrt.formatting import doc_summary
from vilrt.ops.cli import build_parser

TOOL_NAMES = sorted(p.stem for p in TOOLS.glob("*.py"))


class _Built(Exception):
    def __init__(self, parser):
        self.parser = parser


def tool_parser(name: str, monkeypatch) -> argparse.ArgumentParser:
    """The parser tools/<name>.py builds, caught as its main() parses (nothing runs)."""
    def caught(self, *args, **kwargs):
        raise _Built(self)

    module = load_tool(name)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_known_args", caught)
    with pytest.raises(_Built) as built:
        module.main()
    return built.value.parser


def undocumented(parser: argparse.ArgumentParser, prog: str = "") -> list[str]:
    """Options and positionals without a help string, of `parser` and its subcommands."""
    missing = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                missing += undocumented(sub, f"{prog} {name}")
        elif action.help is None:
            missing.append(f"{prog} {'/'.join(action.option_strings) or action.dest}".strip())
    return missing


def test_doc_summary_is_the_whole_first_paragraph_on_one_line():
    assert doc_summary("""First line
    goes on here.

    Second paragraph.""") == "First line goes on here."
    assert doc_summary(None) == ""


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_each_tool_describes_itself_in_a_whole_sentence_and_documents_its_options(name, monkeypatch):
    parser = tool_parser(name, monkeypatch)
    doc = ast.get_docstring(ast.parse((TOOLS / f"{name}.py").read_text()), clean=False)
    if parser.formatter_class is not argparse.RawDescriptionHelpFormatter:  # those show the whole docstring
        assert parser.description == doc_summary(doc)
    assert doc_summary(parser.description).endswith((".", "?")), parser.description
    assert undocumented(parser) == []


def test_every_vilrt_option_has_a_help_string():
    assert undocumented(build_parser(), "vilrt") == []


def test_tables_written_to_a_file_are_wide_not_wrapped_at_80_columns(tmp_path):
    """tools/fault_campaign.py's verdict table wrapped at 80 columns, one word per line, when
    redirected (review): every table console is wide off a terminal."""
    import subprocess
    import sys

    code = ("from rich.table import Table\nfrom vilrt.formatting import table_console\n"
            "t = Table('fault'); t.add_row('kill simserver: ' + 'word ' * 25)\ntable_console().print(t)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "word " * 25 in out
