"""
YAML for user files, with limits: PyYAML's SafeLoader plus caps on size, nesting depth,
aliases and the number of nodes an alias-expanded document holds.

PyYAML's composer recurses once per nesting level (a deeply nested file ends in a
RecursionError) and expands aliases into shared objects that anything walking the result (a
validator, a deep copy, a dump) visits again and again (the "billion laughs" document has a
few hundred bytes and 10^9 leaves). :func:`load` refuses both before constructing anything and
turns every YAML error into one :class:`~kaplan_fcr_ros.errors.InputError` naming the file and
line.
"""

import yaml

from .errors import InputError
from .input_files import read_text

#: Largest file read (bytes); unit and programme files are a few kB.
MAX_BYTES = 1_000_000
#: Deepest nesting of mappings and sequences.
MAX_DEPTH = 32
#: Most alias references (``*name``) in one document.
MAX_ALIASES = 1000
#: Most nodes in one document, every alias counted with the whole node it stands for.
MAX_NODES = 100_000


class LimitedSafeLoader(yaml.SafeLoader):
    """SafeLoader that stops at :data:`MAX_DEPTH`, :data:`MAX_ALIASES` and :data:`MAX_NODES`."""

    def __init__(self, stream, source='YAML'):
        super().__init__(stream)
        self.source = source
        self._depth = 0
        self._nodes = 0
        self._aliases = 0
        self._sizes = {}

    def _fail(self, mark, what):
        line = f', line {mark.line + 1}' if mark is not None else ''
        raise InputError(f'{self.source}{line}: {what}')

    def _count(self, n, mark):
        self._nodes += n
        if self._nodes > MAX_NODES:
            self._fail(mark, f'more than {MAX_NODES} YAML nodes (aliases expanded); '
                             'expected a small configuration file')

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                self._fail(event.start_mark, f'more than {MAX_ALIASES} YAML aliases; expected '
                                             'a small configuration file')
            node = self.anchors.get(event.anchor)
            if node is not None:
                self._count(self._sizes.get(id(node), 1), event.start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            self._fail(event.start_mark, f'nested deeper than {MAX_DEPTH} levels; expected a '
                                         'flat configuration file')
        before = self._nodes
        self._count(1, event.start_mark)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        self._sizes[id(node)] = self._nodes - before
        return node


def yaml_error(exc, source):
    """An InputError for a PyYAML error naming ``source``, line and column and the problem,
    never quoting the text (PyYAML's own message shows the offending line, which in a file
    that is no YAML of ours may be anyone's secret)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        line = f', line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        problem = exc.problem or exc.context or 'invalid YAML'
        return InputError(f'{source}{line}: not valid YAML ({problem})')
    return InputError(f'{source}: not valid YAML ({type(exc).__name__})')


def loads(text, source='YAML'):
    """Parse YAML ``text`` within the limits; ``source`` names it in error messages."""
    if len(text) > MAX_BYTES:
        raise InputError(f'{source}: {len(text)} bytes, expected at most {MAX_BYTES}')
    loader = None
    try:
        loader = LimitedSafeLoader(text, source)  # the reader checks characters here
        return loader.get_single_data()
    except InputError:
        raise
    except yaml.YAMLError as exc:
        raise yaml_error(exc, source) from None
    except RecursionError:
        raise InputError(f'{source}: nested too deeply; expected a flat configuration '
                         'file') from None
    finally:
        if loader is not None:
            loader.dispose()


def load(path, what='file'):
    """Read and parse the YAML file ``path``; ``what`` says what it is (``unit file``).

    Only a regular file of at most :data:`MAX_BYTES` is read (``/dev/zero``, a FIFO or a
    directory is refused with one line, :mod:`kaplan_fcr_ros.input_files`)."""
    from pathlib import Path
    path = Path(path)
    source = f'{what} {path}'
    return loads(read_text(path, source, MAX_BYTES, 'a YAML file'), source)
