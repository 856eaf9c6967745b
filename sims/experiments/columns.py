"""The columns of the result tables of `sims/run.py` and `python -m sims.experiments`: the key of
an episode summary (or a per-row mean of it) and its header."""

COLUMNS: tuple[tuple[str, str], ...] = (
    ("success", "S"), ("spl", "SPL"), ("soft_spl", "SoftSPL"), ("distance_to_goal", "d_g m"),
    ("collisions", "coll."), ("ate", "ATE m"), ("goal_error", "goal err m"))
