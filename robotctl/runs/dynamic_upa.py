"""Dynamic-UPA: UPA during learning (seed 000, sec. 3.5), as a step hook of the controller.

Every training step's reward goes to a :class:`~robotctl.reward.tuning.UPA` that never stops;
the new theta+ and theta- are written into the task's RF before the next step, so the positive
set widens while rewards are rarer than ``p_plus`` and narrows once they are more frequent:
exploration is modulated by learning success. Greedy evaluation steps are left out. The
trajectory (theta and observers per training step) is kept for the run directory's
``dynamic_upa.json``. The tuner's whole state goes into the run's checkpoints
(:meth:`DynamicUPA.state`), so a resumed run goes on from the checkpoint's theta, observers
and steps, as the uninterrupted run did.
"""

from __future__ import annotations

import dataclasses

from robotctl.errors import CheckpointError
from robotctl.loop.controller import StepRecord
from robotctl.reward.expression import RewardFunction
from robotctl.reward.tuning import UPAConfig, make_upa


class DynamicUPA:
    """Step hook tuning ``rf`` during learning towards ``config``'s targets, each parameter
    kept in its estimator's range for a sensor of ``components`` readings in
    ``sensor_range``."""

    def __init__(self, rf: RewardFunction, config: UPAConfig, *,
                 sensor_range: tuple[float, float], components: int) -> None:
        self.rf, self.config = rf, config
        self.upa, self.plus, self.minus = make_upa(rf, config, sensor_range=sensor_range,
                                                   components=components, stop=False)

    def __call__(self, record: StepRecord) -> None:
        if record.evaluation:
            return
        self.upa.update(record.experience.reward)
        self.rf.set(**{self.plus: self.upa.theta_plus, self.minus: self.upa.theta_minus})

    def state(self) -> dict:
        """The tuner's state for a checkpoint (:meth:`restore` takes it back)."""
        return self.upa.state()

    def restore(self, state: dict | None, where: str) -> None:
        """Go on from a checkpointed :meth:`state`, writing its parameters into the RF;
        ``where`` names the checkpoint in the CheckpointError a missing or bad state raises."""
        if state is None:
            raise CheckpointError(f"{where}: holds no Dynamic-UPA state (written by a version "
                                  "that could not resume such a run): start it again with "
                                  "--force")
        try:
            self.upa.restore(state)
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad Dynamic-UPA state ({e!r})") from e
        self.rf.set(**{self.plus: self.upa.theta_plus, self.minus: self.upa.theta_minus})

    def to_json(self) -> dict:
        """``dynamic_upa.json``: the targets, the parameters now and the whole trajectory."""
        return {"p_plus": self.config.p_plus, "p_minus": self.config.p_minus,
                "parameter_plus": self.plus, "parameter_minus": self.minus,
                "theta_plus": self.upa.theta_plus, "theta_minus": self.upa.theta_minus,
                "iterations": self.upa.iterations,
                "trajectory": [dataclasses.asdict(s) for s in self.upa.trajectory]}
