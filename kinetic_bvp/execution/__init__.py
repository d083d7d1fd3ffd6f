"""Execution: :mod:`pool`, the one process pool of the studies (sweeps and the envelope's stress run)."""
