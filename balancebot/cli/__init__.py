"""The ``balancebot`` command line: one module per command."""
