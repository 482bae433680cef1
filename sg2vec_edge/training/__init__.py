"""The paper's protocol: training and cross-validation (``protocol``), its metrics
(``metrics``), bootstrap intervals of held-out figures and of two models' difference
(``bootstrap``), the zero-parameter rules a model is read against (``baselines``), and
an exported file on a dataset (``evaluation``)."""
