"""
Write docs/cli.md, the ``kaplan-fcr`` command reference, from the command line's parser.

Run it after adding or changing a command or an option (``python tools/make_cli_reference.py``);
test/test_cli_reference.py fails until the committed file matches the parser. The text does
not depend on the terminal's width (:mod:`kaplan_fcr_ros.cli.reference`).
"""

from pathlib import Path

from kaplan_fcr_ros.cli.reference import markdown

#: Where the reference goes.
REFERENCE = Path(__file__).resolve().parent.parent / 'docs' / 'cli.md'

if __name__ == '__main__':
    REFERENCE.write_text(markdown())
    print(f'wrote {REFERENCE}')
