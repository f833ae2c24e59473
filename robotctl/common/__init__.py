"""Helpers every room uses and that import nothing of the project above ``robotctl.errors``:
range checks (``checks``), seeded streams (``seeding``), progress lines (``progress``) and atomic
files with strict JSON (``atomic_files``)."""
