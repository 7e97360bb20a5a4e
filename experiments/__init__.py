"""Declared experiments: data files that ``rodforesight reproduce --experiment NAME`` runs.

``paper.toml`` is the paper's results table: its controllers (which registered components each combines),
its rows (case set, overrides, controllers) and the paper's numbers beside them. A user's experiment is a
file of the same schema, passed by path.
"""
