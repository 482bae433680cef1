"""sg2vec-edge: take the sg2vec and DPM collision-prediction models to edge boards.

Data flows one way: scene graph -> padded tensors (:mod:`padding`) -> model
(:mod:`models`) -> artifact (:mod:`exporters`) -> profile -> table.
"""

__version__ = "0.1.0"
