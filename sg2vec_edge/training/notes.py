"""Other libraries' warnings during a run (scikit-learn on a split of one class,
torch), caught instead of printed between the run's lines, so that stderr ends with
the one-line error when there is one, and kept as the run's own when it succeeds."""

from __future__ import annotations

import contextlib
import warnings
from collections import Counter
from pathlib import Path

# Installed packages whose import name is not the one a user knows them by.
KNOWN_AS = {"sklearn": "scikit-learn"}
# What Python's default filters hide from a program's user: notes for developers.
DEVELOPERS_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def _source(filename: str) -> str:
    """The package a warning came from: the folder under site-packages, else the file."""
    parts = Path(filename).parts
    for marker in ("site-packages", "dist-packages"):
        if marker in parts[:-1]:
            name = parts[parts.index(marker) + 1]
            return KNOWN_AS.get(name, name)
    return Path(filename).stem


@contextlib.contextmanager
def recorded_warnings():
    """The warnings raised inside (those for developers aside), caught, not printed;
    the list yielded gets one line per distinct warning when the block ends without an
    error (after one they are dropped: the error is what the user needs)."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # each one counted, not only the first of its line
        for category in DEVELOPERS_WARNINGS:
            warnings.filterwarnings("ignore", category=category)
        yield notes
    counts = Counter(
        (_source(w.filename), w.category.__name__, (str(w.message).strip().splitlines() or [""])[0]) for w in caught
    )
    notes.extend(
        f"{source}: {category}: {message}" + (f" ({count} times)" if count > 1 else "")
        for (source, category, message), count in counts.items()
    )
