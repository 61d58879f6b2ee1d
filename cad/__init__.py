"""cad package."""
