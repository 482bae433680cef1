"""Scene graphs: the paper's extraction rules over object lists (``extraction``), the
vocabularies that name their ids (``vocabulary``), synthetic scenes (``synthetic``)
and the fixed-max-node padding that makes them the exported model's static inputs
(``padding``)."""
