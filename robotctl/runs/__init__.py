"""A run: its configuration (``config``), the composition root (``build``), the built run and
its summaries (``run``), its checkpoints (``checkpoints``), its directory (``directory``) and
SQLite store (``store``), RF parameter files (``rf_params``) and Dynamic-UPA (``dynamic_upa``)."""
