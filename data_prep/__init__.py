"""Data preparation for metacomp-lite: procedural worlds written in the real datasets' layouts.

`data_prep.worlds` renders the vkitti-like (source), kitti-like (target) and void-like (far domain)
worlds; see docs/data_layouts.md for the layouts and docs/decisions.md for the choices.
"""
