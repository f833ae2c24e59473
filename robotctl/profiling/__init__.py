"""The latency profiler behind ``robotctl profile``: stage timers and runs (``profiler``), the
report and its table (``report``)."""
