"""Profiling: the SingleStream timing loop, its inputs, host metadata, profile files."""

PROFILE_SCHEMA = "sg2vec-edge.profile/1"
