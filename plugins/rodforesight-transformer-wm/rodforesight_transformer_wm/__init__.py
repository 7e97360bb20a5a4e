"""A causal Transformer world model for RodForesight, registered as the world model ``transformer``.

This package is cheap to import: the entry point (:mod:`rodforesight_transformer_wm.plugin`) only declares
the model; torch and the network are imported when a configuration selects ``world_model.type =
"transformer"`` (:class:`rodforesight_transformer_wm.world_model.TransformerWorldModel`).
"""

__version__ = "0.1.0"
