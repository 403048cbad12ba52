"""Validation scripts: each reproduces a figure of the paper or a theory check (see README.md)."""
