"""Reference problems and studies: beam validation cases (REFERENCES.md B1-B3)."""

__all__ = []  # nothing of its own: its modules (beams, hale, atr42, winglet, ...) are imported by name
