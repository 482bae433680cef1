"""The two models and everything that is a fact of theirs: the dense modules written for
export (``rgcn``, ``sagpool``, ``sg2vec``, ``dpm``; these import torch), their
configurations and constants (``config``), their export specs (``specs``), how their
queries are built (``queries``) and trained (``fitting``), their weights (``weights``), and the registry with
one entry per model that every other room asks (``registry``).

Nothing here imports torch at import time but the modules themselves, so that a board
timing exported files can read the registry.
"""
