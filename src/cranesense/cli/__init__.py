"""The ``cranesense`` command line (typer): scenarios, simulate, assess, demo."""
