"""The anchored world model: the perception estimate as source, rigid-rod kinematics plus a residual as change."""
