"""pytest plugin for robustcheck (registered through the ``pytest11`` entry point)."""
