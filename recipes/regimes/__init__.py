"""The regime benchmark: when does curation make a policy better than behavioural cloning?

``python -m recipes.regimes`` (see :mod:`recipes.regimes.__main__`): a fast kinematic wiping simulator in
R^d (:mod:`.simulator`), a batched trainer of many small MLP policies (:mod:`.trainer`), the grid of cells and
rows (:mod:`.grid`), the acceptance checks without training (:mod:`.checks`) and the report
(:mod:`.report`, :mod:`.write`) in ``docs/results/regimes.md``.
"""
