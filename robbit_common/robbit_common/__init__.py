"""Robbit shared node plumbing and the graph contract (docs/design.md, "Packages")."""
