"""Native geometrically exact (Simo–Reissner / Cosserat) rod backend: the reference physics."""
