"""What several commands print: a scored test with its rows, and a run that did not complete."""

import sys

from ..core.status import incomplete_result, limit_text, row_verdict, status_of, unchecked
from ..errors import EXIT_INCOMPLETE
from .options import write_json


def print_result(test):
    """Print a results dict: its verdict, notes, assumptions and requirement rows."""
    status = status_of(test)
    print(f'{test["test"]} ({test.get("source") or test.get("edition", "")}): {status}')
    if status == 'partly evaluable':
        print(f'  passes what was checked; not checked: {", ".join(unchecked(test))}')
    for note in test.get('notes', []):
        print(f'  note: {note}')
    fme = (test.get('assumptions') or {}).get('fme')
    if fme:
        print(f'  assumed: {fme["note"]}')
    if status == 'incomplete' and test.get('results'):
        print('  partial rows so far (no verdict can be drawn from them):')
    for r in test.get('results', []):
        verdict = row_verdict(r['passed'])
        print(f'  {r["requirement"]:>9} {r["quantity"]:<26} {r["value"]!s:>12} {r["unit"]:<10}'
              f' limit {limit_text(r):<28} {verdict}')
    if test.get('sine'):
        from ..core.diagnosis import sine_lines
        for line in sine_lines(test):
            print('  ' + line)


def report_incomplete(args, test, edition, reason, partial=None):
    """Say and write (``--json``) that a run did not complete; exit code 3."""
    record = incomplete_result(test, edition, reason, partial)
    print_result(record)
    if getattr(args, 'json', None):
        write_json(args.json, [record])
    print(f'kaplan-fcr: {test}: incomplete ({reason})', file=sys.stderr)
    return EXIT_INCOMPLETE
