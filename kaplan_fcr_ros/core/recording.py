"""
A Recording: one run's sampled signals with their metadata, whatever produced it (the
in-process core, the ROS graph's bag, a TSO CSV log). Every path that scores runs hands
Recordings to :func:`kaplan_fcr_ros.core.document.score_recordings`.

A Recording unpacks like the ``(t, signals, meta, notes)`` tuples of
:func:`~kaplan_fcr_ros.evaluation.recordings.load_recording`.
"""

from dataclasses import dataclass, field
from pathlib import Path

from ..kinds import KIND_RECORDS


@dataclass
class Recording:
    """
    One run.

    Attributes
    ----------
    t : array or None
        Time (s); None when only ``result`` is kept (a sweep scores runs as they finish).
    signals : dict or None
        ``frequency``, ``power_mw`` and the other signals by key.
    metadata : dict
        The run's metadata (``run/metadata`` of a bag; ``csv_metadata`` of a log).
    notes : list of str
        What reading it found (gaps, implausible samples...): put before the score's notes.
    id : str
        Its place in the document (programme entry or manifest line id).
    group : str
        Recordings of one sine set share it (a programme entry's id); '' groups a product's
        periods together (a campaign, ``score`` of files).
    path : str or None
        The file or bag it was read from.
    extra : dict
        Keys the document shows beside the scores (``bag``, ``file``, ``capacity_source``,
        ``note``): copied into the test's entry.
    result : TestResult or None
        Its score when the caller scored it already (then ``t``/``signals`` may be None).
    """

    t: object
    signals: object
    metadata: dict
    notes: list = field(default_factory=list)
    id: str = ''
    group: str = ''
    path: object = None
    extra: dict = field(default_factory=dict)
    result: object = None

    def __iter__(self):
        return iter((self.t, self.signals, self.metadata, self.notes))

    @property
    def grouped(self):
        """Whether it is one period of a sine set (scored with the others of its set)."""
        record = KIND_RECORDS.get(self.metadata.get('kind'))
        return bool(record is not None and record.grouped and
                    not self.metadata.get('not_evaluable'))

    @property
    def product(self):
        return self.metadata.get('product', '')

    @classmethod
    def from_run(cls, run, **fields):
        """A Recording of an in-process :class:`~kaplan_fcr_ros.sim.runner.RunResult`."""
        return cls(run.t, run.signals, run.metadata, **fields)

    @classmethod
    def from_file(cls, path, **csv_options):
        """A bag or TSO CSV file (:func:`~kaplan_fcr_ros.evaluation.recordings.load_recording`)."""
        from ..evaluation.recordings import load_recording
        t, signals, meta, notes = load_recording(path, **csv_options)
        return cls(t, signals, meta, list(notes), path=str(Path(path)))


__all__ = ['Recording']
