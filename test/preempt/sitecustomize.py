"""Put on ``PYTHONPATH`` by the requeue test: in a submitit job's process (the one that runs the
app), install ``test/kill_at.py``'s point ``$KILL_AT`` (e.g. ``preempt:diffusion:4``)."""

import os
import sys

if os.environ.get("KILL_AT") and "SUBMITIT_LOCAL_GLOBALID" in os.environ:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    import kill_at

    # the app's own subprocesses (a library probing its dependencies) do not get the point
    kill_at.install(os.environ.pop("KILL_AT"))
