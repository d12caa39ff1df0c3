"""The in-process runner (virtual time), the robustness sweep, summaries and the passivity audit
accumulator."""
