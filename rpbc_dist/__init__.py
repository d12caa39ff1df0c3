"""rpbc-dist: passive cooperative control of heterogeneous robots over lossy, delayed networks."""
__version__ = "0.1.0"
