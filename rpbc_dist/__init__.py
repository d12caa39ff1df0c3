"""rpbc-dist: passive cooperative control of heterogeneous robots over lossy, delayed networks."""

__version__ = "0.2.0"
"""The version of the package: its single source (pyproject.toml reads it, see there)."""
