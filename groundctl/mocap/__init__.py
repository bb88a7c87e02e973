"""Motion capture in: wire formats, frame conversion, sources, statistics (DESIGN 6)."""
