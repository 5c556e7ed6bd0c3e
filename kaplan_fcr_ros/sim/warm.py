"""
Compile the model once, now: ``python -m kaplan_fcr_ros.sim.warm`` (``make venv`` runs it).

The compiled core is built on its first use on a machine and cached on disk (sim/kernel.py).
Doing that at set-up keeps the one-off cost (20-60 s on a 2-core machine) out of the first
run, where a node process compiling its first tick would miss the tick watchdog.
"""

import sys
import time


def ticks(sides=('governor', 'plant')):
    """Load (or compile) the per-tick functions the governor and plant nodes call (``sides``:
    which), on a one-second run: a node process does it while its launcher claims the
    namespace."""
    from .runner import make_request
    from .stepper import GovernorSide, PlantSide
    requests = [make_request('fcr-n-step', 0.6, 0.0133, stop_s=1)]
    for side in sides:
        {'governor': GovernorSide, 'plant': PlantSide}[side].from_requests(requests).warm()


def main():
    start = time.monotonic()
    from .runner import make_request, simulate
    simulate([make_request('fcr-n-step', 0.6, 0.0133, stop_s=1)], progress=False)
    ticks()
    print(f'kaplan_fcr_ros: compiled model ready ({time.monotonic() - start:.1f} s)',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
