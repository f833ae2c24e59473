"""Many independent runs at once: where they run (``executors``: local processes or Dask, one
BLAS thread each, ``threads``) and a resumable runner over them with a progress bar (``runner``).

Below every room that repeats runs (the experiments, the offline tuning, the benches). This
package module imports nothing heavy (no numpy): a spawned worker imports
:mod:`robotctl.sweeps.threads` through it and limits BLAS threads before numpy loads.
"""
