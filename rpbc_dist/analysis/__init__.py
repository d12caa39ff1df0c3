"""Post-hoc analysis from MCAP logs: summary and passivity audit, replay, figures, clocks."""
