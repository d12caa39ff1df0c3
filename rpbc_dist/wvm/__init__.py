"""Wave variables and the Communication Management Module: pure maths, no I/O (docs/design.md
§1.3–1.4b)."""
