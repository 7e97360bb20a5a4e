"""MuJoCo rod backend: a 1-D ``flexcomp`` discrete elastic rod (MuJoCo >= 4) or the legacy cable plugin."""
