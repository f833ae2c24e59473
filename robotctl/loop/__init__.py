"""The control loop: one robot in one task (``env``), the step loop with its hooks and reflexes
(``controller``), how an action is chosen (``explore``), the background learner
(``learner_thread``) and tuning an RF by exploring an env (``rf_tuning``)."""
