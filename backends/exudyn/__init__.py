"""Exudyn rod backend: geometrically exact 3-D beam elements (SE(3) interpolation), implicit integration."""
