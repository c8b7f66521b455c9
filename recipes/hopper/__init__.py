"""Hopper-v4 recipe (paper Sec. 4, Table 1): expert, imperfect demos, runner `python -m recipes.hopper`."""
