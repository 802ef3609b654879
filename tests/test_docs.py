"""The documentation matches the code: the CLI reference and the links between pages."""

import argparse
import re
from pathlib import Path

from mjxnav import cli, cli_reference

REPO = Path(__file__).resolve().parent.parent


def _flat(text: str) -> str:
  return ' '.join(text.split())


def _sections(md: str) -> dict[str, str]:
  parts = re.split(r'^## `mjxnav ([\w-]+)`$', md, flags=re.M)
  return {name: _flat(body) for name, body in zip(parts[1::2], parts[2::2])}


def test_cli_reference_lists_every_command_and_option():
  """docs/CLI.md holds each subcommand's options and help texts (compared with the text
  wrapping flattened, since argparse's layout differs between Python versions)."""
  md = (REPO / 'docs' / 'CLI.md').read_text()
  sections = _sections(md)
  subs = cli_reference._subparsers(cli.build_parser())
  assert set(sections) == set(subs), 'regenerate: python -m mjxnav.cli_reference > docs/CLI.md'
  for name, parser in subs.items():
    body = sections[name]
    if parser.description:
      assert _flat(parser.description) in body, name
    for action in parser._actions:
      for opt in action.option_strings:
        assert re.search(rf'(?<![\w-]){re.escape(opt)}(?![\w-])', body), (name, opt)
      if action.help and action.help != argparse.SUPPRESS and '%(' not in action.help:
        assert _flat(action.help) in body, (name, action.help)


def test_relative_links_in_docs_point_at_files():
  pages = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
  broken = []
  for page in pages:
    for target in re.findall(r'\]\(([^)#\s]+)(?:#[^)]*)?\)', page.read_text()):
      if re.match(r'^[a-z]+://', target) or target.startswith('mailto:'):
        continue
      if not (page.parent / target).exists():
        broken.append(f'{page.relative_to(REPO)} -> {target}')
  assert not broken, broken
