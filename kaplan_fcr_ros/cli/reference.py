"""
The command reference, docs/cli.md, made from the ``kaplan-fcr`` parser itself.

``tools/make_cli_reference.py`` writes it; ``test/test_cli_reference.py`` checks that the
committed file is the one the parser makes, so that an option added, renamed or re-worded
without regenerating it fails a test. Usage lines are wrapped at a fixed width (:data:`WIDTH`)
whatever the terminal (``COLUMNS``), so the file is the same on every machine.

argparse has no public way to list a parser's actions and subparsers, nor to format one
option the way ``--help`` does; this module reads ``_actions``, ``_choices_actions`` and the
formatter's ``_format_action_invocation`` and ``_expand_help`` for that (as documentation
generators for argparse do).
"""

import argparse
import textwrap

from . import build_parser

#: Width of the usage lines and of the text (characters).
WIDTH = 99

HEADER = """\
# `kaplan-fcr` command reference

Every command, subcommand and option of `kaplan-fcr`, with its help text and default. This
file is made from the command line's parser by `tools/make_cli_reference.py`: do not edit it
by hand; after changing an option, run `python tools/make_cli_reference.py` (a test compares
this file with the parser). Every command also takes `-h`/`--help`.

Exit codes (every command): 0 the work completed and was scored, whatever the verdict; 1 with
`--strict`, a requirement failed (or a product did not prequalify, or the governor does not
conform); 2 a usage or input error, nothing was run; 3 a run is incomplete (interrupted,
crashed, watchdog) or its data are not evaluable; 4 an output error: the work ran but writing
its results failed (full disk, file size limit, read-only), the message names the file, what
was completed and how to go on. A standard output closed by its reader (`| head`) is not an
error.
"""


class FixedWidthFormatter(argparse.HelpFormatter):
    """argparse's formatter at :data:`WIDTH` columns, whatever the terminal."""

    def __init__(self, prog, indent_increment=2, max_help_position=24, width=None):
        super().__init__(prog, indent_increment, max_help_position, width=WIDTH)


def commands(parser, summary=None):
    """
    The parser and each of its commands and subcommands, depth first in the order of
    ``--help``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The top parser (``build_parser()``).
    summary : str, optional
        The one-line help its parent lists it with.

    Yields
    ------
    tuple of (argparse.ArgumentParser, str or None, list of tuple)
        A parser, its summary, and its subcommands as ``(parser, summary)`` pairs.
    """
    children = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            children += [(sub, helps.get(name)) for name, sub in action.choices.items()]
    yield parser, summary, children
    for sub, sub_summary in children:
        yield from commands(sub, sub_summary)


def anchor(prog):
    """The GitHub heading anchor of a command's section (``kaplan-fcr bag recover`` ->
    ``kaplan-fcr-bag-recover``)."""
    return prog.lower().replace(' ', '-')


def _text(text):
    """Help text as Markdown: ``<`` escaped, so that ``campaign/<name>`` is not a tag."""
    return ' '.join(text.split()).replace('<', '\\<')


def _wrapped(text, indent=''):
    """A paragraph or list item wrapped at :data:`WIDTH` (continued ``indent`` further in)."""
    return textwrap.wrap(text, WIDTH, subsequent_indent=indent, break_long_words=False,
                         break_on_hyphens=False)


def _default(action):
    """What an option's default reads as, or None when it has none worth saying. (argparse
    marks a positional taking ``*`` as required, though it takes none: it is not said.)"""
    if action.required and action.nargs not in ('?', '*'):
        return 'required'
    value = action.default
    if value is None or value is argparse.SUPPRESS or action.nargs == 0 or value == []:
        return None
    if value == '':
        return 'empty'
    return f'`{value}`'


def option_lines(parser):
    """One Markdown list item per positional argument and option of a parser (not its
    subcommands, nor ``-h``): the option as ``--help`` shows it, its help and default,
    wrapped at :data:`WIDTH`."""
    formatter = FixedWidthFormatter(parser.prog)
    lines = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        line = f'- `{formatter._format_action_invocation(action)}`'
        if action.help and action.help is not argparse.SUPPRESS:
            line += f': {_text(formatter._expand_help(action))}'
        default = _default(action)
        if default:
            line += f' (default: {default})' if default != 'required' else ' (required)'
        lines += _wrapped(line, '  ')
    return lines


def section(parser, summary, children):
    """The Markdown section of one command: heading, usage, description, subcommands and
    options."""
    parser.formatter_class = FixedWidthFormatter
    lines = [f'## {parser.prog}', '', '```text', parser.format_usage().rstrip(), '```', '']
    description = parser.description or summary
    if description:
        lines += _wrapped(_text(description)) + ['']
    if children:
        lines += ['Commands:', '']
        for sub, sub_summary in children:
            lines += _wrapped(f'- [`{sub.prog}`](#{anchor(sub.prog)}): '
                              f'{_text(sub_summary or "")}', '  ')
        lines.append('')
    options = option_lines(parser)
    if options:
        lines += ['Options:', ''] + options + ['']
    return lines


def markdown(parser=None):
    """
    The whole reference as Markdown text.

    Parameters
    ----------
    parser : argparse.ArgumentParser, optional
        The parser to describe (default: a fresh ``build_parser()``; its formatters are set
        to :class:`FixedWidthFormatter`).

    Returns
    -------
    str
        The text of docs/cli.md.
    """
    parser = parser or build_parser()
    lines = [HEADER]
    for entry in commands(parser):
        lines += section(*entry)
    return '\n'.join(lines).rstrip() + '\n'
