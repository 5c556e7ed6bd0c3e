"""
Verdicts and exit codes from results dicts.

A results dict is what scoring writes for one test (``ScoredTest.to_dict()``, one entry of a
results JSON): ``evaluable``, ``passed``, ``results`` (requirement rows), ``notes``, and for a
run that did not complete ``status``, ``complete`` and ``partial``. These functions read one
verdict word from it and one exit code (:mod:`kaplan_fcr_ros.errors`) from a list of them or
from a programme's results document; every command and every caller judges with them.
"""

from ..errors import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_OK


def status_of(test):
    """
    One verdict word for a results dict.

    Parameters
    ----------
    test : dict
        A results dict.

    Returns
    -------
    str
        ``incomplete`` (partial, or from a run that did not complete), ``not evaluable``,
        ``informational`` (no requirement to pass), ``partly evaluable`` (passes what was
        checked, but some rows could not be checked), ``pass`` or ``FAIL``.
    """
    if test.get('status') == 'incomplete' or test.get('complete') is False \
            or test.get('partial') is True:
        return 'incomplete'
    if not test.get('evaluable', False):
        return 'not evaluable'
    if test.get('passed') is None:
        return 'informational'
    if test['passed'] and unchecked(test):
        return 'partly evaluable'
    return 'pass' if test['passed'] else 'FAIL'


def limit_text(row, digits=5):
    """
    A result row's limit as it reads: ``>= 0.195``, ``<= -2.918``, ``> 0``, ``within
    [-3.6859, -2.918]`` (its ``bound``; a row without one shows the number alone), each number to
    ``digits`` significant digits; ``-`` without a limit. The console and the report tables
    say it this one way.
    """
    limit = row.get('limit')
    if limit is None:
        return '-'

    def num(x):
        return '-' if x is None else f'{float(x):.{digits}g}'
    if isinstance(limit, (list, tuple)):
        text = f'[{", ".join(num(x) for x in limit)}]'
        return f'within {text}' if row.get('bound') == 'within' else text
    bound = row.get('bound')
    return f'{bound} {num(limit)}' if bound in ('>=', '<=', '>', '<') else num(limit)


def row_verdict(passed, unchecked='-'):
    """
    The verdict word of one requirement row: ``pass``, ``FAIL``, or ``unchecked`` (the
    caller's mark, e.g. a dash) for a row that holds no verdict (``passed`` null).
    """
    if passed is None:
        return unchecked
    return 'pass' if passed else 'FAIL'


def unchecked(test):
    """
    Requirement rows of a results dict that the data could not check.

    Parameters
    ----------
    test : dict
        A results dict.

    Returns
    -------
    list of str
        The rows with ``passed`` null and a "not evaluable" note (e.g. 1b without the FCR-N
        capacity, 13 without the mode signal), as ``'1b dP_ss_ramp7'`` strings.
    """
    return [f'{r["requirement"]} {r["quantity"]}' for r in test.get('results', [])
            if r.get('passed') is None and str(r.get('note') or '').startswith('not evaluable')]


def with_status(test):
    """
    The results dict with ``status`` and ``complete`` added.

    Parameters
    ----------
    test : dict
        A results dict (not changed).

    Returns
    -------
    dict
        A copy with ``status`` (:func:`status_of`) and ``complete``; a partial one stays
        partial and its ``passed`` is withdrawn (null), as no verdict can be drawn from it.
    """
    status = status_of(test)
    out = dict(test, status=status, complete=status != 'incomplete')
    if status == 'incomplete':
        out['passed'] = None
    return out


def incomplete_result(test, edition, reason, partial=None):
    """
    The record written for a run that did not complete.

    Parameters
    ----------
    test : str
        The test's name.
    edition : str or Edition
        The requirements edition the run was for.
    reason : str
        Why it did not complete (``interrupted``, the watchdog's message...): a note.
    partial : dict, optional
        The partial results dict received so far; its rows are kept.

    Returns
    -------
    dict
        A results dict with ``status`` ``incomplete``, ``complete`` false, ``passed`` null,
        the reason among its notes, and ``partial`` true when it keeps partial rows.
    """
    base = dict(partial or {'test': test, 'edition': str(edition), 'evaluable': False,
                            'passed': None, 'results': []})
    base.update(status='incomplete', complete=False, passed=None,
                notes=list(base.get('notes', [])) + [f'incomplete: {reason}'])
    if partial:
        base['partial'] = True
    return base


def incomplete_document(edition, reason):
    """
    The results document of a programme that did not complete before any test was scored.

    Parameters
    ----------
    edition : str
        The requirements edition it was for.
    reason : str
        Why it did not complete (``interrupted``...).

    Returns
    -------
    dict
        ``status`` ``incomplete``, ``complete`` false, the ``reason``, no tests and no
        summary (its exit code, :func:`document_exit_code`, is 3).
    """
    return {'status': 'incomplete', 'complete': False, 'reason': reason,
            'edition': str(edition), 'tests': [], 'summary': {}}


def exit_code(tests, strict=False):
    """
    The exit code for a list of results dicts.

    Parameters
    ----------
    tests : list of dict
        Results dicts.
    strict : bool
        ``--strict``: a failed requirement is exit 1, and a test that passes what was checked
        but could not check every requirement (``partly evaluable``) is no pass for a gate
        either (exit 3).

    Returns
    -------
    int
        ``EXIT_INCOMPLETE`` (3) when there are none or any is incomplete or not evaluable,
        else ``EXIT_FAILED`` (1) with ``strict`` when any failed, else ``EXIT_OK`` (0).
    """
    statuses = [status_of(t) for t in tests]
    if not statuses or any(s in ('incomplete', 'not evaluable') for s in statuses):
        return EXIT_INCOMPLETE
    if strict and 'partly evaluable' in statuses:
        return EXIT_INCOMPLETE
    if strict and 'FAIL' in statuses:
        return EXIT_FAILED
    return EXIT_OK


def document_exit_code(document, strict=False):
    """
    The exit code of a results document (``prequal``, a campaign, ``score --manifest``).

    Parameters
    ----------
    document : dict
        The results document: ``tests`` and the per-product ``summary``.
    strict : bool
        ``--strict``: a gate. An incomplete test set, or a test that passes only what could
        be checked, is exit 3; a product that did not prequalify is exit 1.

    Returns
    -------
    int
        ``EXIT_INCOMPLETE`` (3) when nothing was scored, or a product or a test is
        incomplete or not evaluable; with ``strict`` also when a product's required test set
        is incomplete (``summary[product]['complete']``) or a test is partly evaluable; else
        ``EXIT_FAILED`` (1) with ``strict`` when a product did not prequalify; else
        ``EXIT_OK`` (0).
    """
    summary = document.get('summary') or {}
    tests = document.get('tests') or []
    statuses = [status_of(t) for t in tests]
    if not summary or not tests or any(s in ('incomplete', 'not evaluable') for s in statuses) \
            or any(p.get('not_evaluable') for p in summary.values()):
        return EXIT_INCOMPLETE
    if strict and (any(not p.get('complete', True) for p in summary.values())
                   or 'partly evaluable' in statuses):
        return EXIT_INCOMPLETE
    if strict and not all(p.get('prequalified') for p in summary.values()):
        return EXIT_FAILED
    return EXIT_OK


#: The former name (``prequal``'s rule is every document's).
prequal_exit_code = document_exit_code
