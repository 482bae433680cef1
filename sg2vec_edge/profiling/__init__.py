"""Profiling: the SingleStream timing loop, its inputs, host metadata, profile files."""
