"""
The prequalification report as evidence (prequal/report.py, evidence.py, pdf.py): provenance
at the top, the completeness statement, margins in % of their basis in every table, and a
PDF beside the HTML with the same content. Documents are those of a real run of
examples/short_programme.yaml, with the completeness keys added by hand where a test needs
them (the shapes issue 14 gives them).
"""

import copy
import re
from pathlib import Path

import pytest
from pypdf import PdfReader

from kaplan_fcr_ros import __version__
from kaplan_fcr_ros.prequal.programme import run_programme
from kaplan_fcr_ros.prequal.report import write_report
from kaplan_fcr_ros.provenance import sha256_input

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / 'examples' / 'short_programme.yaml'


@pytest.fixture(scope='module')
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp('short')
    document, scored, groups = run_programme(SHORT, out=out / 'run', progress=False,
                                             bags=False)
    return out, document, scored, groups


def _write(short, name, document):
    out, _document, scored, groups = short
    html = write_report(document, scored, groups, out / name, workers=1)
    pdf = html.with_name('report.pdf')
    text = '\n'.join(page.extract_text() for page in PdfReader(pdf).pages)
    return html.read_text(), ' '.join(text.split())


def _incomplete(document):
    doc = copy.deepcopy(document)
    missing = [{'what': 'fcr-n-sine:10', 'text': 'the 10 s period of the FCR-N sine set is '
                'not in the programme'},
               {'what': 'fcr-n-step at low load', 'text': 'no FCR-N step near Y0 = 0.5'}]
    borrowed = [{'requirements': ['8', '9', '10'], 'from': 'fcr-d-down',
                 'text': 'the FCR-D sine set is shared by both directions'}]
    doc['summary']['fcr-n'].update(status='incomplete', missing=missing, borrowed=borrowed)
    doc['completeness'] = {'complete': False, 'text': 'The programme is incomplete: 2 tests '
                           'are missing; no verdict of prequalification can be given.',
                           'products': {'fcr-n': {'complete': False, 'missing': missing,
                                                  'borrowed': borrowed}}}
    return doc


def _stability_row(document):
    test = next(t for t in document['tests'] if t.get('sine'))
    return next(r for r in test['results'] if r['quantity'] == 'stability_margin')


def test_the_report_opens_with_the_provenance_of_the_result(short):
    _out, document, _scored, _groups = short
    html, pdf = _write(short, 'plain', document)
    record = document['provenance']
    assert re.fullmatch('[0-9a-f]{40}', record['software']['commit'])
    top = html.split('<h2>Summary</h2>')[0]  # all of it before the summary
    for text in (__version__, record['software']['commit'], record['created'],
                 record['unit']['sha256'], record['unit']['characteristic_sha256'],
                 sha256_input(SHORT), 'simulation (all 2 tests)',
                 'between the tested periods',  # the default: no extrapolation
                 'T_FME = 1 s'):
        assert text in top, text
        assert text in pdf, text


def test_an_older_results_document_without_the_new_keys_still_renders(short):
    _out, document, _scored, _groups = short
    old = copy.deepcopy(document)
    del old['provenance']
    old.pop('completeness')
    for entry in old['summary'].values():
        for key in ('status', 'complete', 'missing', 'borrowed', 'sine_sets'):
            entry.pop(key, None)
    for test in old['tests']:
        del test['origin']
    html, pdf = _write(short, 'old', old)
    assert 'Provenance</th><td class="l">not recorded' in html
    assert 'does not say whether the programme is complete' in html
    assert 'Completeness not recorded' in pdf
    assert '>not prequalified<' in html  # the status follows from "prequalified"


def test_an_incomplete_programme_is_a_warning_listing_each_missing_test(short):
    _out, document, _scored, _groups = short
    html, pdf = _write(short, 'incomplete', _incomplete(document))
    box = html.split('<h2>Provenance</h2>')[0]
    assert '<div class="box"><b>WARNING: INCOMPLETE.</b>' in box
    for text in ('the 10 s period of the FCR-N sine set is not in the programme',
                 'no FCR-N step near Y0 = 0.5', 'borrowed from fcr-d-down'):
        assert text in box and text in pdf, text
    assert 'WARNING: INCOMPLETE. The programme is incomplete: 2 tests are missing' in pdf
    # the summary: the product's status, and Requirement 8 (it fails) marked as borrowed
    assert '<td class="warn">incomplete</td>' in html
    assert '<td class="fail borrowed">FAIL (borrowed)</td>' in html
    assert 'FAIL (borrowed)' in pdf


def test_the_report_says_each_verdict_in_the_words_of_the_console(short):
    # A test that passes what was checked but not every row, and one that did not complete:
    # the console (core/status.status_of) says "partly evaluable" and "incomplete"; before
    # (issue 23), the HTML and the PDF said "pass" and "FAIL". A product summary of an older
    # document without its status but with complete false: "incomplete" (before: "not
    # prequalified", from prequalified alone).
    from kaplan_fcr_ros.core.status import status_of
    _out, document, _scored, _groups = short
    doc = copy.deepcopy(document)
    step, sines = doc['tests'][0], doc['tests'][1]
    for row in step['results']:
        row['passed'] = True
    step['passed'] = True
    step['results'].append({'requirement': '13', 'quantity': 'mode_sequence', 'value': None,
                            'limit': None, 'unit': '', 'passed': None, 'margin': None,
                            'note': 'not evaluable: no governor/performance_mode_up'})
    sines.update(status='incomplete', complete=False)
    assert (status_of(step), status_of(sines)) == ('partly evaluable', 'incomplete')
    entry = doc['summary']['fcr-n']
    entry.pop('status')
    entry['complete'] = False
    html, pdf = _write(short, 'words', doc)
    for test in (step, sines):
        heading = f'Test {test["id"]}: {test["test"]}'
        assert f'{heading} &mdash; {status_of(test)}</h3>' in html
        assert f'{heading} \u2014 {status_of(test)}' in pdf
    assert '>incomplete<' in html.split('<h2>Tests</h2>')[0]


def test_margins_are_in_percent_of_their_basis_in_every_table(short):
    _out, document, _scored, _groups = short
    html, pdf = _write(short, 'margins', document)
    row = _stability_row(document)  # R = 0.236 against 0.43: -45 % of the limit
    shown = f'{100 * row["margin"]:+.1f} %'
    assert shown == '-45.0 %'
    tests = html.split('<h2>Tests</h2>')[1]
    assert f'<td>{shown}</td><td class="l">the limit</td>' in tests  # the per-test table
    why = html.split('<h2>Why it fails, and what would help</h2>')[1].split('<h2>')[0]
    assert f'<td>{shown}</td><td class="l">the limit</td>' in why  # the failing rows
    assert '<th>margin (%)</th><th class="l">margin of</th>' in tests
    # the limit says which way it goes (issue 25: ">= 0.43", not "0.430")
    assert f'stability_margin 0.236 >= 0.43 {shown} the limit FAIL' in pdf


def test_the_pdf_holds_the_summary_the_tests_and_the_figures(short):
    out, document, _scored, _groups = short
    _html, pdf = _write(short, 'contents', document)
    reader = PdfReader(out / 'contents' / 'report.pdf')
    images = sum(len(page.images) for page in reader.pages)
    assert images == 4  # the step's time series, Bode, Nyquist and disturbance
    for text in ('Summary per product', 'Failing rows', 'Test 1: fcr-n-step',
                 'Test 2-4: fcr-n-sine', 'dP_ss_down', 'incomplete',
                 f'run {document["provenance"]["created"]}'):
        assert text in pdf, text


def test_a_prequalified_product_s_failing_cells_say_k_red_in_html_and_pdf(short):
    # Issue 25: FCR-D down of the study programme is "prequalified 5.91 MW" while its
    # Requirement 1 and 1b cells said FAIL, and only the console said why ("reduced by
    # K_red, within its allowed range"). Here the short programme's FCR-N entry is made such
    # a product (prequalified, Requirement 1 failing at full dP_theo, K_red,ss 0.95): each of
    # its reducible cells says "FAIL (K_red)" and a note under the table says why; a HARD
    # requirement (8) failing is not marked (it fails the product).
    _out, document, _scored, _groups = short
    doc = copy.deepcopy(document)
    entry = doc['summary']['fcr-n']
    entry['requirements'].update({'1': False})
    entry.update(prequalified=True, status='prequalified', k_red_ss=0.95)
    from kaplan_fcr_ros.prequal import evidence
    assert evidence.reduced_requirements(entry) == ['1']
    html, pdf = _write(short, 'k_red', doc)
    note = 'fcr-n, Requirement 1: FAIL (K_red): fails at the full dP_theo; the product is ' \
        'prequalified at the capacity reduced by K_red,ss 0.950'
    assert 'FAIL (K_red)' in html and note in html
    assert 'FAIL (K_red)' in pdf and 'Reduced by K_red: ' + note in pdf
    hard = copy.deepcopy(entry)
    hard['requirements']['8'] = False
    assert evidence.reduced_requirements(hard) == ['1']  # 8 has no reduction factor
    assert evidence.reduced_requirements(dict(entry, prequalified=False)) == []
