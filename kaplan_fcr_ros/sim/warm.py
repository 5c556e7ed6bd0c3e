"""
Compile the model once, now: ``python -m kaplan_fcr_ros.sim.warm`` (``make venv`` runs it).

The compiled core is built on its first use on a machine and cached on disk (sim/kernel.py).
Doing that at set-up keeps the one-off cost (20-60 s on a 2-core machine) out of the first
run, where a node process compiling its first tick would miss the tick watchdog.
"""

import sys
import time


def main():
    start = time.monotonic()
    from .runner import make_request, simulate
    from .stepper import Lockstep
    request = make_request('fcr-n-step', 0.6, 0.0133, stop_s=1)
    simulate([request], progress=False)  # the whole-trajectory loop
    both = Lockstep.from_requests([request])
    both.governor.warm()  # the per-tick functions the nodes call
    both.plant.warm()
    print(f'kaplan_fcr_ros: compiled model ready ({time.monotonic() - start:.1f} s)',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
