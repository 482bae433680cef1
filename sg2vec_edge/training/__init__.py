"""The paper's protocol: training and cross-validation (``protocol``) with its
settings (``settings``), what it does with each kind of query (``tasks``), the clips a
model can use (``clips``), other libraries' warnings kept as the run's own
(``notes``), the files a run writes (``records``); its metrics (``metrics``),
bootstrap intervals of held-out figures and of two models' difference
(``bootstrap``), the zero-parameter rules a model is read against (``baselines``), and
an exported file on a dataset (``evaluation``)."""
