"""Command line interface (``distill``)."""
