"""Plants and r-passive local controllers (point mass, URDF arms, differential drive) and the per-
agent core (docs/design.md §1.5)."""
