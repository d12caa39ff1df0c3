"""Data formats: scenario (YAML), host plan, channel models, wire packets, Zenoh keys, MCAP topics.
Imports nothing else of the project."""
