"""sg2vec-edge: take the sg2vec and DPM collision-prediction models to edge boards.

Data flows one way: scene graph (``scenegraph``) -> padded tensors
(``scenegraph.padding``) -> model (``models``) -> artifact (``exporters``) -> profile
(``profiling``, ``meters``) -> table (``report``); ``docs/architecture.md`` draws the
rooms.
"""

from importlib import metadata

try:
    __version__ = metadata.version("sg2vec-edge")
except metadata.PackageNotFoundError:  # the sources run without being installed
    __version__ = "0+unknown"
