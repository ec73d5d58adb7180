"""Session-wide settings of the test processes.

pytest-xdist runs one test process per core, and many tests start processes of their own (a
run's workers, the examples, the command line): each of them single-threaded, as the package's
own workers are (``torch.set_num_threads(1)``), keeps the cores from being oversubscribed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
