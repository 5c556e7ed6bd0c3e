"""
docs/cli.md, the command reference, is the one the ``kaplan-fcr`` parser makes.

The reference is generated (tools/make_cli_reference.py, kaplan_fcr_ros/cli/reference.py);
these tests fail when an option is added, renamed or re-worded without regenerating it, and
check that the generated text names every command and option and does not depend on the
terminal's width.
"""

import argparse
from pathlib import Path

from kaplan_fcr_ros.cli import build_parser
from kaplan_fcr_ros.cli.reference import commands, markdown

REFERENCE = Path(__file__).resolve().parent.parent / 'docs' / 'cli.md'


def test_the_committed_reference_is_the_one_the_parser_makes():
    assert REFERENCE.read_text() == markdown(), (
        'docs/cli.md does not match the kaplan-fcr parser: run '
        '`python tools/make_cli_reference.py` and commit docs/cli.md')


def test_the_reference_does_not_depend_on_the_terminal_width(monkeypatch):
    monkeypatch.setenv('COLUMNS', '40')
    narrow = markdown()
    monkeypatch.setenv('COLUMNS', '250')
    assert markdown() == narrow


def test_every_command_and_option_has_its_entry_with_its_help():
    text = markdown()
    sections = {s.split('\n', 1)[0]: s for s in text.split('\n## ')[1:]}
    # 1 top level + 18 commands (characteristic: issue 18; layout and serve: issue 17;
    # soft-plc: issue 15; plc: issue 24) + bag recover + unit show and capacity + plc check
    # (kaplan-fcr --help)
    assert len(sections) == 23
    for parser, _summary, _children in commands(build_parser()):
        section = sections[parser.prog]
        assert f'usage: {parser.prog} ' in section
        flowed = ' '.join(section.replace('\\<', '<').split())  # unwrapped, unescaped
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            name = action.option_strings[0] if action.option_strings else (
                action.metavar or action.dest)
            assert f'\n- `{name}' in section, f'{parser.prog}: {name} missing'
            if action.help:
                help_text = ' '.join(action.help.replace('%%', '%').split())
                assert help_text in flowed, f'{parser.prog} {name}: help missing'
    run = sections['kaplan-fcr run']
    assert '- `--load Y0`: load setpoint as GV opening (pu), default 0.6\n' in run
    assert "`--droop EP`: the tested product's droop in pu (0.04 = 4 %), default 0.04" in run
    assert '- `--out DIR`: where bags go (default runs/) (default: `runs`)' in run
    capacity = sections['kaplan-fcr unit capacity']
    assert '- `--load Y0` (required)' in capacity


def test_a_new_option_changes_the_reference():
    # The comparison with docs/cli.md can fail: an option added to a command shows up.
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sub.choices['run'].add_argument('--colour', default='blue', help='the colour of the run')
    text = markdown(parser)
    assert text != markdown()
    assert '- `--colour COLOUR`: the colour of the run (default: `blue`)' in text
