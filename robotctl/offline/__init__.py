"""Offline parameter test and simulated-annealing tuning on the experiences of a run store.

Seed 003 tunes its learners without moving the robot: transitions recorded under a random policy
(``robotctl record``, or any run directory) are replayed to learners with many parameter settings.

- :mod:`~robotctl.offline.data`: a run directory's experiences as arrays (:class:`Transitions`).
- :mod:`~robotctl.offline.space`: the tunable parameters per learner, as discrete lists under
  the seed's names, mapped onto the learner config dataclasses; parameter files.
- :mod:`~robotctl.offline.paramtest`: the parameter test (90/10 split per repeat, sequential
  presentation, error curve, guessing line, crossing) behind ``robotctl evaluate``.
- :mod:`~robotctl.offline.annealing`: simulated annealing, resumable from its history;
  :mod:`~robotctl.offline.sweep`: a ``robotctl tune`` sweep, its energies on an executor and its
  state file.

The repeats run on :mod:`robotctl.sweeps.executors` (local processes or Dask).
"""
