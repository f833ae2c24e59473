"""One module per ``robotctl`` subcommand; see :mod:`robotctl.cli` for what each provides."""
