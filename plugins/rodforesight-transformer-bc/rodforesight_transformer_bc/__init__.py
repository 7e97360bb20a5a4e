"""One-stage deterministic Transformer behaviour cloning for RodForesight (the policy ``transformer-bc``).

The paper's second direct baseline: a deterministic network that maps the two latest side + wrist label
frames to one 16-action sequence and drives the whole task from the initial pose. This package is cheap to
import: the entry point (:mod:`rodforesight_transformer_bc.plugin`) only declares the policy; torch and the
network are imported when a configuration selects ``stage2.type = "transformer-bc"``.
"""

__version__ = "0.1.0"
