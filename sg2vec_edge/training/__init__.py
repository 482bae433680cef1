"""The paper's protocol: training and cross-validation (``protocol``), its metrics
(``metrics``), and an exported file on a dataset (``evaluation``)."""
