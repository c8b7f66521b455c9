"""Franka wiping recipe (paper Sec. 4, Table 2): `python -m recipes.franka_wipe`."""
