"""Host metadata for a profile: the board side's facts (``board.facts``, the collector
a board's supervisor runs too, so that a local and a ``--remote`` profile of a machine
have the same keys with the same meanings) and the versions of the libraries that
measured."""

from __future__ import annotations

from ..board.facts import host_facts
from ..util.versions import library_versions


def host_metadata() -> dict:
    return {**host_facts(), "versions": library_versions()}
