"""Cameras, rendering of semantic masks and depth, segmentation, and geometry reconstruction."""
