"""
The report as a PDF (``report.pdf`` beside ``report.html``), for printing and filing with a
TSO: the same items as the HTML page (:mod:`.evidence`): provenance, the completeness
statement, the summary per product, the failing rows, the per-test tables and the figures.

Written with fpdf2 (pure Python: tables and PNG images without a browser or a system
library); text in DejaVu Sans, the font matplotlib ships, so that Greek letters and math
signs print. Every page's footer names the software version, commit and run date.
"""

import struct
from pathlib import Path

import matplotlib
from fpdf import FPDF

from ..core.status import status_of
from . import evidence

FONT_DIR = Path(matplotlib.get_data_path()) / 'fonts' / 'ttf'
#: Fill colours of the verdict classes (RGB), as the HTML page's.
FILL = {'pass': (217, 242, 217), 'fail': (248, 208, 208), 'warn': (251, 231, 181)}
#: A4 landscape, margins (mm).
MARGIN_MM = 12
#: Resolution the figures were saved at (plots.DPI): their size on paper follows from it.
FIGURE_DPI = 110
MAX_FIGURE_H_MM = 150
CELL_PAD_MM = 0.8
HEAD_FILL = (240, 240, 240)


class _Report(FPDF):
    footer_text = ''

    def footer(self):
        self.set_y(-9)
        self.set_font('DejaVu', size=7)
        self.set_text_color(110)
        self.cell(0, 4, f'{self.footer_text}    page {self.page_no()}/{{nb}}', align='R')
        self.set_text_color(0)


def _png_size(path):
    """(width, height) in pixels from a PNG's IHDR chunk."""
    with open(path, 'rb') as handle:
        head = handle.read(24)
    return struct.unpack('>II', head[16:24])


def _footer_text(document):
    record = document.get('provenance') or {}
    software = record.get('software') or {}
    commit = (software.get('commit') or 'commit unknown')[:12]
    return (f'{software.get("name", "kaplan_fcr_ros")} {software.get("version", "")} '
            f'{commit}{"+" if software.get("dirty") else ""}; run '
            f'{record.get("created", "date not recorded")}')


class _Writer:
    def __init__(self, document, title, wait=None):
        self.wait = wait or (lambda path: None)
        pdf = _Report(orientation='L', unit='mm', format='A4')
        pdf.set_margins(MARGIN_MM, MARGIN_MM, MARGIN_MM)
        pdf.set_auto_page_break(True, margin=MARGIN_MM + 2)
        pdf.add_font('DejaVu', '', FONT_DIR / 'DejaVuSans.ttf')
        pdf.add_font('DejaVu', 'B', FONT_DIR / 'DejaVuSans-Bold.ttf')
        pdf.add_font('DejaVuMono', '', FONT_DIR / 'DejaVuSansMono.ttf')
        pdf.footer_text = _footer_text(document)
        pdf.set_title(title)
        pdf.set_creator('kaplan_fcr_ros')
        pdf.alias_nb_pages()
        pdf.add_page()
        self.pdf, self.document = pdf, document

    @property
    def width(self):
        return self.pdf.epw

    def heading(self, text, size=13, keep_mm=20):
        """A heading, on a new page unless ``keep_mm`` of what follows fits below it."""
        pdf = self.pdf
        if pdf.will_page_break(size * 0.8 + keep_mm):
            pdf.add_page()
        pdf.ln(2)
        pdf.set_font('DejaVu', 'B', size)
        pdf.multi_cell(0, size * 0.5, text, new_x='LMARGIN', new_y='NEXT')
        pdf.ln(1)
        pdf.set_font('DejaVu', size=8)

    def text(self, text, size=8):
        """A paragraph (``\\n`` starts a new line), left aligned."""
        pdf = self.pdf
        pdf.set_font('DejaVu', size=size)
        line_h = size * 0.45
        for line in self.wrap(text, self.width):
            if pdf.will_page_break(line_h):
                pdf.add_page()
                pdf.set_font('DejaVu', size=size)
            pdf.cell(0, line_h, line, new_x='LMARGIN', new_y='NEXT')
        pdf.ln(1)

    def wrap(self, text, width):
        """
        ``text`` broken into lines at most ``width`` wide in the current font: at spaces, a
        word longer than a line cut where it must be (fpdf2's line breaking measures every
        character of every candidate line: slow for the report's paragraphs).
        """
        pdf = self.pdf
        measure = pdf.get_string_width
        space = measure(' ')
        lines = []
        for paragraph in text.split('\n'):
            line, used = [], 0.0
            for word in paragraph.split(' '):
                w = measure(word)
                while w > width:  # a path or hash longer than the line
                    if line:
                        lines.append(' '.join(line))
                        line, used = [], 0.0
                    cut = len(word)
                    while cut > 1 and measure(word[:cut]) > width:
                        cut = max(1, int(cut * width / measure(word[:cut])) - 1)
                    lines.append(word[:cut])
                    word = word[cut:]
                    w = measure(word)
                if line and used + space + w > width:
                    lines.append(' '.join(line))
                    line, used = [], 0.0
                used += (space if line else 0.0) + w
                line.append(word)
            lines.append(' '.join(line))
        return lines

    def box(self, head, text, items, fill):
        pdf = self.pdf
        pdf.set_fill_color(*fill)
        pdf.set_font('DejaVu', 'B', 10)
        pdf.multi_cell(0, 5.5, f'{head} {text}'.strip(), border='LTR', fill=True,
                       new_x='LMARGIN', new_y='NEXT', padding=(1.5, 2, 0.5, 2))
        pdf.set_font('DejaVu', size=8)
        body = '\n'.join(f'\u2022 {item}' for item in items)
        pdf.multi_cell(0, 4 if body else 1, body, border='LBR', fill=True, new_x='LMARGIN',
                       new_y='NEXT', padding=(0.5, 2, 1.5, 2) if body else 0)
        pdf.ln(2)

    def table(self, header, rows, widths, size=7, mono=()):
        """
        ``rows`` of ``[(text, css class)]`` as a ruled table, the header repeated on each
        page it continues on; columns in ``mono`` in DejaVu Sans Mono. Drawn cell by cell
        (fpdf2's own table lays every cell out twice: ten times slower for our tables).
        """
        pdf = self.pdf
        total = sum(widths)
        widths = [w * self.width / total for w in widths] if total > self.width else widths
        line_h = size * 0.42
        if header:
            self._row([(h, 'head') for h in header], widths, size, line_h, ())
        for cells in rows:
            if self._row(cells, widths, size, line_h, mono, fits=True) is False:
                pdf.add_page()
                if header:
                    self._row([(h, 'head') for h in header], widths, size, line_h, ())
                self._row(cells, widths, size, line_h, mono)
        pdf.ln(2)

    def _lines(self, text, width):
        if '\n' not in text and self.pdf.get_string_width(text) <= width - 2 * CELL_PAD_MM:
            return [text]
        return self.wrap(text, width - 2 * CELL_PAD_MM)

    def _row(self, cells, widths, size, line_h, mono, fits=False):
        """Draw one table row; with ``fits``, return False (drawing nothing) at a page end."""
        pdf = self.pdf
        laid = []
        for i, ((text, cls), w) in enumerate(zip(cells, widths)):
            pdf.set_font('DejaVuMono' if i in mono else 'DejaVu',
                         'B' if cls == 'head' else '', size)
            laid.append(self._lines(str(text), w))
        height = max(len(lines) for lines in laid) * line_h + 2 * CELL_PAD_MM
        if fits and pdf.will_page_break(height):
            return False
        x, y = pdf.l_margin, pdf.get_y()
        pdf.set_draw_color(190)
        for i, ((text, cls), w, lines) in enumerate(zip(cells, widths, laid)):
            fill = HEAD_FILL if cls == 'head' else \
                next((FILL[c] for c in cls.split() if c in FILL), None)
            if fill:
                pdf.set_fill_color(*fill)
            pdf.rect(x, y, w, height, style='DF' if fill else 'D')
            pdf.set_font('DejaVuMono' if i in mono else 'DejaVu',
                         'B' if cls == 'head' else '', size)
            for k, line in enumerate(lines):
                pdf.set_xy(x + CELL_PAD_MM, y + CELL_PAD_MM + k * line_h)
                pdf.cell(w - 2 * CELL_PAD_MM, line_h, line)
            x += w
        pdf.set_xy(pdf.l_margin, y + height)
        return True

    @staticmethod
    def figure_size(path, max_h=MAX_FIGURE_H_MM):
        """(width, height) on paper (mm): its size at ``FIGURE_DPI``, at most ``max_h`` high."""
        px_w, px_h = _png_size(path)
        w = px_w / FIGURE_DPI * 25.4
        h = w * px_h / px_w
        scale = min(1.0, max_h / h)
        return w * scale, h * scale

    def figures(self, paths, max_h=MAX_FIGURE_H_MM):
        """Figures left to right, as many to a row as fit the page's width."""
        pdf = self.pdf
        for path in paths:
            self.wait(path)
        sizes = [self.figure_size(p, max_h) for p in paths]
        sizes = [(min(w, self.width), min(w, self.width) * h / w) for w, h in sizes]
        row = []
        for path, (w, h) in zip(paths, sizes):
            if row and sum(rw for _p, rw, _rh in row) + 3 * len(row) + w > self.width:
                self._figure_row(row)
                row = []
            row.append((path, w, h))
        if row:
            self._figure_row(row)

    def _figure_row(self, row):
        pdf = self.pdf
        height = max(h for _p, _w, h in row)
        if pdf.will_page_break(height):
            pdf.add_page()
        x, y = pdf.l_margin, pdf.get_y()
        for path, w, h in row:
            pdf.image(str(path), x=x, y=y, w=w, h=h)
            x += w + 3
        pdf.set_y(y + height + 2)


def _completeness(writer, document):
    c = evidence.completeness(document)
    items = evidence.completeness_items(document)
    if not c['known']:
        writer.box('Completeness not recorded.', 'This results document does not say whether '
                   'the programme is complete: check the tests below against the programme '
                   'required.', items, (240, 240, 240))
    elif c['complete']:
        writer.box('Complete.', c['text'], items, (238, 248, 238))
    else:
        writer.box('WARNING: INCOMPLETE.', c['text'], items, FILL['warn'])


def _provenance(writer, document):
    writer.heading('Provenance')
    rows = [[(label, ''), (text, '')] for label, text, _mono in
            evidence.provenance_items(document)]
    writer.table([], rows, [55, 210], size=7.5)
    inputs = evidence.input_rows(document)
    if inputs:
        writer.table(['input log', 'kind', 'SHA-256'],
                     [[(p, ''), (k, ''), (h, '')] for p, k, h in inputs], [130, 14, 110],
                     size=6.5, mono=(2,))


def _summary(writer, document):
    writer.heading('Summary per product')
    header = evidence.summary_header()
    widths = [20] + [15.5] * len(evidence.REQUIREMENT_ORDER) + [15, 15, 26, 18]
    writer.table(header, evidence.summary_rows(document), widths, size=6.5)
    reduced = evidence.reduced_notes(document)
    if reduced:
        writer.text('Reduced by K_red: ' + '; '.join(reduced), size=7)
    notes = evidence.borrowed_notes(document)
    if notes:
        writer.text('Borrowed verdicts: ' + '; '.join(notes), size=7)
    points = [[(s['product'], ''), (p['test'], ''),
               (evidence.plain(p['operating_point'].get('load_gv'), 2), ''),
               (evidence.plain(p['dP_theo_mw'], 2), ''), (evidence.plain(p['k_red']), ''),
               (evidence.plain(p['capacity_mw'], 2), ''), (p.get('capacity_source') or '', '')]
              for s in document['summary'].values() for p in s['points']]
    if points:
        header = ['product', 'test', 'Y0', 'dP_theo (MW)', 'K_red',
                  'capacity if prequalified (MW)', 'dP_theo from']
        widths = [22, 35, 14, 22, 16, 30, 120]
        if not any(row[-1][0] for row in points):  # no capacity sources: no column
            header, widths, points = header[:-1], widths[:-1], [row[:-1] for row in points]
        writer.text('Capacity per tested operating point', size=8)
        writer.table(header, points, widths, size=6.5)


def _failures(writer, document):
    diagnosis = document.get('diagnosis') or {}
    shown = [(product, d) for product, d in diagnosis.items()
             if d['failures'] or d['not_evaluable']]
    if not shown:
        return
    writer.heading('Failing rows')
    for product, d in shown:
        writer.text(product, size=9)
        if d['failures']:
            rows = [[(text, '') for text in cells]
                    for cells in evidence.failure_rows(d['failures'])]
            writer.table(evidence.failure_header(), rows,
                         [10, 34, 18, 40, 18, 22, 12, 18, 20], size=6.5)
        lines = [n['text'] for n in d['not_evaluable']]
        if not document['summary'].get(product, {}).get('prequalified'):
            lines.append(f'Capacity: {d["capacity"]["text"]}')
        lines += d['hints']
        if lines:
            writer.text('\n'.join(f'\u2022 {line}' for line in lines), size=7)


def _tests(writer, document, images):
    writer.heading('Tests', keep_mm=40)
    for test in document['tests']:
        writer.heading(f'Test {test["id"]}: {test["test"]} \u2014 '
                       f'{status_of(test)}', size=10, keep_mm=30)
        writer.text(evidence.test_meta(test), size=7)
        if test.get('sine'):
            writer.table(evidence.sine_header(),
                         [[(text, '') for text in cells] for cells in evidence.sine_rows(test)],
                         [20, 25, 22, 25, 20], size=6.5)
        rows = [[(text, cls if i == 7 else '') for i, text in enumerate(cells)]
                for cells, cls in evidence.test_rows(document, test)]
        writer.table(evidence.test_header(), rows, [10, 40, 18, 22, 12, 18, 18, 14, 113],
                     size=6.5)
        if test['id'] in images and not test.get('sine'):
            writer.figures([images[test['id']]])


def write_pdf(document, path, title, meta='', sine_images=(), images=None, wait=None):
    """
    Write the report of ``document`` as a PDF.

    Parameters
    ----------
    document : dict
        A results document (``prequal`` or a scored campaign).
    path : path
        The PDF to write.
    title, meta : str
        The report's title and its line under the title (plain text).
    sine_images : sequence of path
        The frequency-response figures (Bode, Nyquist, disturbance), in order.
    images : dict, optional
        Test id -> its time-series figure (PNG).
    wait : callable, optional
        ``wait(path)`` returns once the figure ``path`` is on disk (figures still being
        drawn elsewhere); called before each figure is placed.

    Returns
    -------
    Path
    """
    writer = _Writer(document, title, wait)
    writer.heading(title, size=15)
    if meta:
        writer.text(meta, size=8)
    _completeness(writer, document)
    _provenance(writer, document)
    _summary(writer, document)
    _failures(writer, document)
    if sine_images:
        writer.heading('Frequency response', keep_mm=110)
        writer.figures(list(sine_images), max_h=110)
    _tests(writer, document, images or {})
    path = Path(path)
    writer.pdf.output(str(path))
    return path
