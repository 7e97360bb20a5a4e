"""RodForesight's controller core: interfaces, task model, configuration, plugin registry and orchestration.

``rodforesight.core`` imports no backend, perception or policy module; those reach it through the
plugin registry (:mod:`rodforesight.core.registry`).
"""

__version__ = "0.1.0"
