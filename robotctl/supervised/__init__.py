"""Learning with a supervisor (seeds 001/002): the corridor's four actions (``actions``), its
discrete-event states and masks (``deds``) and the supervisor's table (``supervisor``)."""
