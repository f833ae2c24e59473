"""One BLAS/OpenMP thread per worker process; imported before numpy in a spawned worker.

Several workers share the machine's cores: BLAS threads inside each would oversubscribe them, and
a fixed thread count keeps the floating-point work the same in every process. The variables are
read by the BLAS libraries when numpy loads, so this module must not import numpy (nor may
:mod:`robotctl` or :mod:`robotctl.sweeps`, which it is imported through). Dask's nanny sets the
same variables for its workers (``distributed.nanny.pre-spawn-environ``).
"""

from __future__ import annotations

import logging
import os
import sys

VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread() -> None:
    """Initializer of a spawned worker: set the thread variables to 1 for this process.

    This is the worker's own environment, set before anything reads it; the parent process's
    environment is left alone.
    """
    if "numpy" in sys.modules:  # e.g. the parent's main script imports numpy at its top
        logging.getLogger(__name__).warning(
            "numpy was loaded before the worker could limit its BLAS threads to 1 (does the "
            "main script import numpy at its top?); results may differ across processes")
        return
    for name in VARIABLES:
        os.environ[name] = "1"
