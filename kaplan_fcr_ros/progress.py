"""Wording shared by the progress lines of ``prequal``, ``launch`` and real-time runs."""


def format_duration(seconds):
    """``'45 s'``, ``'3.5 min'`` or ``'1.2 h'`` for a wall time; ``'?'`` when not known (NaN)."""
    if seconds != seconds:
        return '?'
    seconds = max(0.0, float(seconds))
    if seconds < 120:
        return f'{seconds:.0f} s'
    if seconds < 7200:
        return f'{seconds / 60:.1f} min'
    return f'{seconds / 3600:.1f} h'
