"""
Result records: one row per checked quantity, one record per test.

JSON shape (``TestResult.to_dict``)::

    {"test", "product", "direction", "edition", "operating_point", "capacity_mw",
     "evaluable", "notes", "results": [{"requirement", "quantity", "value", "limit", "unit",
     "passed", "margin"}], "sine": [...], "reduction": {...}, "assumptions": {...}}

``limit`` is a number (a bound) or ``[low, high]``; ``bound`` says which way it goes
(``>=``, ``<=``, ``>`` or ``within``; absent for a row whose limit its requirement alone
tells).
``margin`` is signed and normalised (positive passes): for a bound, the distance to it divided
by ``|dP_theo|`` or by the limit itself; for a margin requirement, the reported margin.
``passed`` is None where a row is informational or could not be evaluated.
"""

from dataclasses import dataclass, field


@dataclass
class Result:
    requirement: str
    quantity: str
    value: float
    limit: object
    unit: str
    passed: object  # True, False or None (informational / not evaluable)
    margin: object = None
    note: str = ''
    #: Which way the limit goes: '>=' (at least), '<=' (at most), '>' (more than), 'within'
    #: ([low, high]); '' for a row whose limit is told by its requirement alone.
    bound: str = ''

    def to_dict(self):
        out = {'requirement': self.requirement, 'quantity': self.quantity,
               'value': _num(self.value), 'limit': _num(self.limit), 'unit': self.unit,
               'passed': self.passed, 'margin': _num(self.margin)}
        if self.bound:
            out['bound'] = self.bound
        if self.note:
            out['note'] = self.note
        return out


def _timing_dict(timing):
    return {k: _timing_dict(v) if isinstance(v, dict) else
            v if isinstance(v, (bool, int, str)) or v is None else _num(v)
            for k, v in timing.items()}


def _num(x):
    if isinstance(x, (list, tuple)):
        return [_num(v) for v in x]
    if x is None:
        return None
    if isinstance(x, complex):
        return [_num(x.real), _num(x.imag)]
    try:
        value = float(x)
    except (TypeError, ValueError):
        return x
    return round(value, 6) if value == value else None


@dataclass
class TestResult:
    __test__ = False

    test: str
    product: str
    direction: str
    edition: str
    operating_point: dict
    capacity_mw: float
    results: list = field(default_factory=list)
    sine: list = field(default_factory=list)
    reduction: dict = field(default_factory=dict)
    evaluable: bool = True
    notes: list = field(default_factory=list)
    source: str = ''
    assumptions: dict = field(default_factory=dict)  # e.g. {'fme': {...}} of sine scoring
    info: dict = field(default_factory=dict, repr=False)  # plot data, not in the JSON
    timing: dict = field(default_factory=dict)  # real-time runs: the timing gate's figures
    #: The governor's setpoints judged (evaluation/setpoints.py: range, start, response).
    setpoints: dict = field(default_factory=dict)
    #: The settle phase before the test signal, when the run had one (evaluation/settle.py).
    settle: dict = field(default_factory=dict)
    #: The endurance variant (True/False), None when the data do not tell (in the JSON when
    #: known: the completeness of a test set counts endurance tests).
    endurance: object = None
    #: Where the test stands in its document (a programme entry's or manifest line's id) and
    #: what the document says of it beside the scores (``bag``, ``file``, ``capacity_source``,
    #: ``note``, ``origin``...): the results core sets them; ``to_dict`` leaves them out,
    #: :meth:`entry` gives the document's form.
    id: str = field(default='', repr=False)
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def passed(self):
        """True or False; None when nothing was checked (informational, e.g. replay)."""
        flags = [r.passed for r in self.results if r.passed is not None]
        if self.evaluable and not flags:
            return None
        return self.evaluable and all(flags)

    def to_dict(self):
        out = {'test': self.test, 'product': self.product, 'direction': self.direction,
               'edition': self.edition, 'operating_point': self.operating_point,
               'capacity_mw': _num(self.capacity_mw), 'evaluable': self.evaluable,
               'passed': self.passed, 'notes': list(self.notes),
               'results': [r.to_dict() for r in self.results]}
        if self.sine:
            out['sine'] = [{k: _num(v) for k, v in row.items()} for row in self.sine]
        if self.reduction:
            out['reduction'] = {k: _num(v) for k, v in self.reduction.items()}
        if self.source:
            out['source'] = self.source
        if self.assumptions:
            out['assumptions'] = {k: dict(v) if isinstance(v, dict) else v
                                  for k, v in self.assumptions.items()}
        if self.timing:
            out['timing'] = _timing_dict(self.timing)
        if self.setpoints:
            out['setpoints'] = _timing_dict(self.setpoints)
        if self.settle:
            out['settle'] = _timing_dict(self.settle)
        if self.endurance is not None:
            out['endurance'] = bool(self.endurance)
        return out

    @property
    def programme_id(self):
        """The former name of :attr:`id` (set on programme and campaign results)."""
        return self.id

    @property
    def bags(self):
        """The former attribute of a programme's sine set: its bags, ``extra['bags']``."""
        return self.extra.get('bags')

    @property
    def capacity_source(self):
        """The former attribute of a campaign's test: ``extra['capacity_source']``."""
        return self.extra.get('capacity_source')

    def entry(self):
        """The test as a results document lists it: :meth:`to_dict` with ``id`` and the
        document's own keys (``extra``)."""
        out = self.to_dict()
        if self.id:
            out['id'] = self.id
        out.update(self.extra)
        return out


def bounded(requirement, quantity, value, low, high, unit, scale):
    """A row checking ``low <= value <= high``; margin in units of ``scale``."""
    passed = bool(low <= value <= high)
    margin = min(value - low, high - value) / scale if scale else None
    return Result(requirement, quantity, value, [low, high], unit, passed, margin,
                  bound='within')


def at_least(requirement, quantity, value, limit, unit, scale):
    return Result(requirement, quantity, value, limit, unit, bool(value >= limit),
                  (value - limit) / scale if scale else None, bound='>=')


def at_most(requirement, quantity, value, limit, unit, scale):
    return Result(requirement, quantity, value, limit, unit, bool(value <= limit),
                  (limit - value) / scale if scale else None, bound='<=')
