"""Rod physics backends: ``cosserat`` (the native reference), ``exudyn`` and ``mujoco``."""
