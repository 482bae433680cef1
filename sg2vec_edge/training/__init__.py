"""The paper's protocol: training and cross-validation (``protocol``) with its
settings (``settings``; each kind of query's epochs are its registry entry's
``fitting``, in ``models``), the clips a model can use (``clips``), other libraries' warnings kept as the run's own
(``notes``), the files a run writes (``records``); its metrics (``metrics``),
bootstrap intervals of held-out figures and of two models' difference
(``bootstrap``), the zero-parameter rules a model is read against (``baselines``), and
an exported file on a dataset (``evaluation``)."""
