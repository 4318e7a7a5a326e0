"""The expert of record-experts (DESIGN §4): the classical corridor planner, run receding-horizon.

Modules, bottom up: ``grid`` (inflated occupancy grid), ``search`` (A*, shortening, rasterising;
numba kernels in ``_kernels``), ``corridor`` (boxes along the path, constraint-point boxes),
``verify`` (exact checks of a trajectory), ``planner`` (one replanning step, an episode),
``stage`` (``main``: sharded over episodes, writes experts.h5), ``io`` (the schema).
Importing this package imports nothing heavy.
"""
