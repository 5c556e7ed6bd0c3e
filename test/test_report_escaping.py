"""
No markup from any input reaches report.html unescaped (issue 27 item 3): the report is built
so that every value goes through one escaping step (prequal/report.py ``_h``/``_join``, on
markupsafe), and this test feeds markup through every free-text field a user controls: the
unit's name and file, the programme, the edition's path, the manifest, test ids, file and bag
names, notes, capacity sources, provenance paths, the governor's names.

Before: ``score BAG --edition 'dir/e<img src=x onerror=alert(1)>.yaml' --out o`` wrote the
edition raw into report.html (the provenance table escaped the same value), and
``s["product"]``, ``p["test"]`` were interpolated raw.
"""

import copy
import json
import re
import shutil
from pathlib import Path

import pytest

from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.prequal.programme import run_programme
from kaplan_fcr_ros.prequal.report import write_report

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / 'examples' / 'short_programme.yaml'
MARK = '<img src=x onerror=alert(1)>'
ESCAPED = '&lt;img src=x onerror=alert(1)&gt;'
#: The document's free-text fields (whatever the user named or wrote).
FREE_TEXT = {'programme', 'name', 'unit_source', 'manifest', 'id', 'notes', 'file', 'files',
             'bag', 'bags', 'text', 'source', 'path', 'note', 'origin', 'names', 'test',
             'characteristic', 'reason'}


def _poison(value, key=None):
    if isinstance(value, dict):
        return {k: _poison(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [_poison(v, key) for v in value]
    if isinstance(value, str) and key in FREE_TEXT:
        return value + MARK
    return value


def _tags(html):
    return re.findall(r'<[^>]*>', html)


def _assert_clean(html):
    bad = [t for t in _tags(html) if 'onerror' in t or t.startswith('<img') and
           'src="data:image/png;base64,' not in t]
    assert not bad, bad[:5]
    assert 'onerror=alert(1)' not in html.replace(ESCAPED, '')


@pytest.fixture(scope='module')
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp('esc')
    document, runs, groups = run_programme(SHORT, out=out / 'run', progress=False,
                                           bags=False)
    return out, document, runs, groups


@pytest.mark.parametrize('kind', ['programme', 'campaign', 'graph'])
def test_markup_in_any_free_text_field_is_escaped_in_the_html(short, kind):
    out, document, runs, groups = short
    doc = copy.deepcopy(document)
    if kind == 'campaign':
        doc.update(kind='campaign', manifest='m.yaml')
    if kind == 'graph':
        doc['device_under_test'] = {'governor': 'external', 'names': ['g'], 'mode': 'stepped',
                                    'layout': 'single', 'namespace': 'ns'}
    doc = _poison(doc)
    html = write_report(doc, runs, groups, out / kind, workers=1).read_text()
    _assert_clean(html)
    # Every poisoned field that the report shows shows the markup as text.
    assert html.count(ESCAPED) >= 10, html.count(ESCAPED)
    for shown in ('Programme <b>short' if kind != 'campaign' else 'Field campaign <b>short',
                  'Test 1' + ESCAPED):
        assert shown in html, shown


def test_the_issue_s_edition_path_with_markup_through_score(tmp_path, cli_run):
    bag, _online = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')  # shared
    folder = tmp_path / f'dir{MARK.replace("/", "")}'
    folder.mkdir()
    edition = folder / f'e{MARK.replace("/", "")}.yaml'
    shutil.copy(ROOT / 'config' / 'requirements' / '2025.yaml', edition)
    out = tmp_path / 'o'
    code = cli_main(['score', str(bag), '--edition', str(edition), '--out', str(out)])
    assert code in (0, 3)
    html = (out / 'report.html').read_text()
    _assert_clean(html)
    assert 'e' + ESCAPED.replace('/', '') in html or ESCAPED in html
    document = json.loads((out / 'results.json').read_text())
    assert MARK.replace('/', '') in document['edition']  # the JSON keeps the value as given


def test_the_model_against_measured_section_escapes_its_values():
    from kaplan_fcr_ros.identify.compare import html_section
    comparison = {'rows': [{'product': 'fcr-n' + MARK, 'requirement': '1' + MARK,
                            'predicted_passed': True, 'predicted_margin': 0.1,
                            'measured_passed': None, 'measured_margin': None,
                            'agree': None}], 'agree': 0, 'compared': 0}
    section = str(html_section(comparison, 'measured' + MARK + '.json'))
    _assert_clean(section)
    assert section.count(ESCAPED) == 3 and '<td>pass</td>' in section
    assert '<td>&ndash;</td>' in section  # our own entities kept
