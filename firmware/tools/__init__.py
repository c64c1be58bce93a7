"""Generators of the firmware's tables and headers (a package for the import contract only)."""
