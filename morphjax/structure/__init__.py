"""Geometrically nonlinear corotational beam: sections, elements, assembly."""

__all__ = []  # nothing of its own: its modules (section, element, assembly, kinematics) are imported by name
