"""The synchroniser's engagement phases (PlantState.PHASE_*): a module of their own, so that
code that only names them (numerics, the nodes, analysis) does not import the plant and SciPy."""
NEUTRAL, DETENT, FREE_FLY_RING, BLOCKING, UNBLOCKING, FREE_FLY_HUB, INDEXING, LOCKED = range(8)
PHASE_NAMES = ("neutral", "detent", "free_fly_ring", "blocking", "unblocking",
               "free_fly_hub", "indexing", "locked")
