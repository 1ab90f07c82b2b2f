"""Planning: request -> problem -> heuristic -> solve -> report (DESIGN.md, Layout)."""
